"""The whole gearbox: a 7-speed dual clutch transmission with reverse — two input shafts, each behind its
clutch, and four double-sided synchronisers on the output side, each side of each one the paper's
synchroniser (:class:`~plant.model.Plant`) with the parameters of its gear.

Layout (docs/physics.md, "The whole gearbox"): the odd input shaft carries 1st, 3rd, 5th and 7th, the even
one 2nd, 4th, 6th and reverse; the rails are 1/3 and 5/7 (odd), 2/4 and 6/R (even), written
"gear at −travel / gear at +travel", so 4th sits at +travel of 2/4 as the paper's synchroniser does.

Physics, and what is taken as given:

- A gear's synchroniser is the paper's with the 4th-gear set scaled (:mod:`.gears`). Reverse's gear is
  driven from its shaft through an idler, so it turns against the shaft: ω_G = −ω_shaft/γ_R, while the hub
  turns with the output as in every gear. Its plant has the hub at +ω_out and the drum and shaft negated
  (the shaft seen through the idler; the drag laws, odd in the speeds, then reach the gear with the idler's
  sign): reverse synchronises the shaft to −γ_R·ω_out — to standstill with the car at rest, against the
  engine's direction when it rolls forward.
- Each rail is a double-acting cylinder with two on/off solenoids: the one that pushes towards the gear
  being engaged is the paper's *active* cylinder, the other its *idle* one.
- The vehicle gives the output speed, the engine (clutch drum) speed and which clutch is closed
  (:meth:`Gearbox.set_drive`). The shaft behind the closed clutch turns with the engine; the other floats. A
  floating shaft starts at the drum's speed (the paper's initial condition) and then drifts under its drag,
  integrated by its carrier's plant: towards the drum's speed where the open wet clutch's drag dominates,
  down where windage and bearings do (a dry clutch). Both drag groups are the shaft's own, reflected to
  whichever gear carries it, so the drift does not depend on which one does. While a synchroniser works on
  the shaft, the shaft is that synchroniser's gear (its plant's slip).
- The rails of one shaft are gated (a mechanical interlock, as shift gates have): a rail may leave neutral
  only while the other rail of its shaft rests in neutral, and no rail moves on the shaft behind the closed
  clutch (its torque holds an engaged sleeve fast; no synchroniser brings the engine to a gear's speed); a
  command that would move one anyway is refused and counted (:attr:`Rail.refused`) — never two gears on one
  shaft.
- A rail at rest (in neutral, or engaged and locked) with both solenoids off is not integrated: its plant
  is frozen until a solenoid is energised, so idle rails cost next to nothing. It is put to rest when the
  sleeve has stopped, its pressures are below 1 % of supply and (in neutral, carrying its shaft) its gear's
  slip has settled; a rail in neutral beside the shaft's carrier takes the shaft's speed when next commanded.

Speeds rad/s, positions m (the sensors mm), times s.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from dctsim.dbc.layout import GEARS, RAIL_OF_GEAR, RAILS, SHAFT_OF_GEAR, SHAFT_OF_RAIL, SHAFTS
from dctsim.ground.errors import ParamError
from dctsim.plant import state as st
from dctsim.plant.gearbox.gears import gear_params, idler
from dctsim.plant.model import SHIFTS, Plant
from dctsim.plant.params import CLUTCH_FILES, Value

#: the plant that carries a shaft floating in neutral at the start: the paper's 4th on the even shaft, 3rd
REFERENCE = {"odd": ("1/3", "3"), "even": ("2/4", "4")}
#: a rail is put to rest below this fraction of the supply pressure in both cylinders and solenoids
REST_PRESSURE_FRACTION = 0.01
REST_SPEED = 5e-3  # m/s
REST_SLIP_CHANGE = 0.01  # rad/s over a tick: the gear's slip has settled on its drag
NEUTRAL_WINDOW = 0.5e-3  # m


@dataclass
class Rail:
    """One double-sided synchroniser: its two plants (made when first used) and which one carries the
    sleeve."""

    name: str
    minus: str  # the gear at −travel
    plus: str  # the gear at +travel
    shaft: str
    plants: dict[str, Plant] = field(default_factory=dict)
    side: str | None = None  # the gear whose plant carries the sleeve (None: no plant used yet, neutral)
    moving: bool = False  # integrated in the last tick (False: at rest, its plant frozen)
    toward_minus: bool = False  # the solenoids as commanded
    toward_plus: bool = False
    refused: int = 0  # ticks a command was refused by the shift gate (the shaft's other rail not in neutral)
    seized: bool = False  # a fault injected: the fork no longer moves, whatever is commanded
    steps: int = 0  # plant steps integrated (a rail at rest adds none)

    @property
    def position(self) -> float:
        """Sleeve travel, m, + towards the +travel gear."""
        side = self.side
        if side is None:
            return 0.0
        x = float(self.plants[side].S[st.POSITION])
        return -x if side == self.minus else x

    @property
    def engaged(self) -> str | None:
        """The gear this rail has engaged (splines interlocked), or None."""
        side = self.side
        if side is None:
            return None
        return side if self.plants[side].M[st.LOCKED] == 1 else None

    @property
    def in_neutral(self) -> bool:
        return self.engaged is None and abs(self.position) < NEUTRAL_WINDOW


class Gearbox:
    """The four rails, the two input shafts and the drive the vehicle gives; stepped like :class:`Plant`.

    A floating shaft's speed is integrated by one plant, its *carrier*: the plant of the gear that last
    worked on the shaft (the paper's 4th on the even shaft at the start), which goes on in neutral under its
    drag — so a pre-selection starts from the shaft as the single synchroniser has it, to the last digit."""

    def __init__(
        self,
        clutch: str = "wet",
        shift: str = "up",
        alignment: float = 0.25,
        path: str | Path | None = None,
        engaged: tuple[str, ...] = (),
        drive: tuple[float, float, str | None] | None = None,
        overrides: Mapping[str, Value] | None = None,
    ):
        """``shift``: the drive at the start, as the paper's cases have it — the odd clutch closed with 3rd
        (``"up"``) or 5th (``"down"``) carrying the engine at the parameter set's output speed, the even
        shaft floating at the drum's speed, every sleeve in neutral. ``engaged``: gears engaged at the
        start (at most one a shaft), e.g. ``("1",)`` to pull away; ``drive``: the start's (output speed,
        engine speed, rad/s, the shaft behind the closed clutch) instead of the paper's; ``path`` and
        ``overrides``: the 4th-gear parameter file (default ``clutch``'s) and changes to it, as ``--set``
        gives them, for every gear (:func:`~.gears.gear_params`)."""
        if shift not in SHIFTS:
            raise ParamError(f"shift must be one of {SHIFTS}, not {shift!r}")
        if clutch not in CLUTCH_FILES:
            raise ParamError(f"clutch must be one of {sorted(CLUTCH_FILES)}, not {clutch!r}")
        self.clutch = clutch
        self.alignment = alignment
        self.params = {gear: gear_params(clutch, gear, path, overrides) for gear in GEARS}
        self.rails = {name: Rail(name, *pair, SHAFT_OF_RAIL[name]) for name, pair in RAILS.items()}
        p4 = self.params["4"]
        self.dt = p4.step
        self.time = 0.0
        self._steps = 0
        self.output_speed = p4.output_speed
        carrying = p4.upshift_ratio if shift == "up" else p4.downshift_ratio  # 3rd or 5th: the engine
        self.engine_speed = carrying * p4.output_speed
        self.driving: str | None = "odd"
        if drive is not None:
            self.output_speed, self.engine_speed, self.driving = drive
        shafts = [SHAFT_OF_GEAR[g] for g in engaged]
        if len(set(shafts)) != len(shafts) or not set(engaged) <= set(GEARS):
            raise ParamError(f"engaged: at most one of {GEARS} a shaft, not {engaged!r}")
        #: each floating shaft's carrier rail (its plant integrates the shaft), None behind a closed clutch
        self.carrier: dict[str, str | None] = {"odd": None, "even": None}
        for gear in engaged:
            rail = self.rails[RAIL_OF_GEAR[gear]]
            rail.side = gear
            self._place(rail, gear).start_engaged()
        for shaft, (name, gear) in REFERENCE.items():
            if shaft == self.driving:
                continue
            if shaft in shafts:  # its engaged gear carries it
                self.carrier[shaft] = RAIL_OF_GEAR[engaged[shafts.index(shaft)]]
                continue
            rail = self.rails[name]  # floating in neutral: its reference gear's plant, at the drum's speed
            rail.side = gear
            self._place(rail, gear)
            self.carrier[shaft] = name

    # -- inputs --------------------------------------------------------------------------------------
    def set_drive(self, output_speed: float, engine_speed: float, driving: str | None) -> None:
        """The vehicle side: output shaft speed, engine (clutch drum) speed, rad/s, and the shaft whose
        clutch is closed (``"odd"``, ``"even"``, None for both open). A shaft whose clutch opens floats from
        its speed now, carried by the rail that has a gear engaged on it (or last worked on it)."""
        if driving not in (None, *SHAFTS):
            raise ParamError(f"driving must be odd, even or None, not {driving!r}")
        self.output_speed, self.engine_speed = output_speed, engine_speed
        for shaft, rails in SHAFTS.items():
            if shaft == driving:
                self.carrier[shaft] = None
            elif self.carrier[shaft] is None:
                used = [r for r in rails if self.rails[r].side is not None]
                engaged = [r for r in used if self.rails[r].engaged is not None]
                self.carrier[shaft] = (engaged + used)[0] if used else None
        self.driving = driving
        for rail in self.rails.values():
            if rail.side is not None:
                self._drive(rail.plants[rail.side], rail.side)

    def command(self, rail: str, toward_minus: bool = False, toward_plus: bool = False) -> None:
        """A rail's two solenoids: the one pushing towards its −travel gear, the one towards +travel."""
        r = self.rails[rail]
        r.toward_minus, r.toward_plus = bool(toward_minus), bool(toward_plus)

    # -- stepping --------------------------------------------------------------------------------------
    def advance_to(self, t_end: float) -> None:
        n = round(t_end / self.dt) - self._steps
        if n <= 0:
            return
        for rail in self.rails.values():
            self._advance_rail(rail, t_end, n)
        self._steps += n
        self.time = self._steps * self.dt

    def seize(self, rail: str, seized: bool = True) -> None:
        """Fault injection: ``rail``'s fork seizes where it is (its sleeve moves no more), or frees again."""
        self.rails[rail].seized = seized

    def cylinders_below(self, fraction: float) -> bool:
        """Every rail's cylinders below ``fraction`` of the supply pressure (a rail never used is vented)."""
        for rail in self.rails.values():
            if rail.side is None:
                continue
            plant = rail.plants[rail.side]
            limit = fraction * plant.params.supply_pressure / 1e5
            s = plant.sensors()
            if s.cylinder1_bar >= limit or s.cylinder2_bar >= limit:
                return False
        return True

    def _advance_rail(self, rail: Rail, t_end: float, n: int) -> None:
        if rail.seized:
            return
        commanded = rail.toward_minus or rail.toward_plus
        if commanded and not self._gate_open(rail):
            rail.refused += 1
            commanded = False
        carrier = self.carrier[rail.shaft] == rail.name
        if not (commanded or rail.moving) and (not carrier or rail.engaged is not None):
            return  # at rest, not carrying a floating shaft in neutral: nothing to integrate
        carrying = carrier and rail.engaged is None
        if commanded:
            wanted = rail.plus if rail.toward_plus else rail.minus
            if rail.side != wanted and rail.in_neutral:
                self._hand_over(rail, wanted)
            elif rail.in_neutral and not carrier and self.carrier[rail.shaft] is not None:
                self._take_shaft(rail)  # its free gear turns with the shaft another plant carried
            self.carrier[rail.shaft] = rail.name if self.driving != rail.shaft else None
        assert rail.side is not None
        plant = rail.plants[rail.side]
        if not rail.moving:
            plant.resume(self._steps * self.dt)  # frozen until now
        on_side = rail.toward_plus if rail.side == rail.plus else rail.toward_minus
        away = rail.toward_minus if rail.side == rail.plus else rail.toward_plus
        plant.command(active=on_side and commanded, idle=away and commanded)
        slip_before = float(plant.S[st.SLIP])
        plant.advance_to(t_end)
        rail.steps += n
        rail.moving = commanded or not self._at_rest(plant, slip_before if carrying else None)

    def _gate_open(self, rail: Rail) -> bool:
        """The rail's shaft is not behind the closed clutch (whose torque holds an engaged sleeve fast, and
        whose engine no synchroniser can bring to a gear's speed), and the shaft's other rail rests in
        neutral (the shift gate)."""
        if self.driving == rail.shaft:
            return False
        return all(self.rails[other].in_neutral for other in SHAFTS[rail.shaft] if other != rail.name)

    def _hand_over(self, rail: Rail, gear: str) -> None:
        """The sleeve, in neutral, goes from one side's plant to ``gear``'s (or a rail's first plant is
        made): its travel and speed mirrored, each cylinder now the other's role, the gear placed at the
        speed its shaft turns."""
        shaft_speed = self.shaft_speed(rail.shaft)
        before = rail.plants[rail.side] if rail.side is not None else None
        rail.side = gear
        plant = self._place(rail, gear, shaft_speed)
        if before is not None:
            S, B = plant.S, before.S
            S[st.POSITION], S[st.VELOCITY] = -B[st.POSITION], -B[st.VELOCITY]
            S[st.P_ACTIVE], S[st.P_IDLE] = B[st.P_IDLE], B[st.P_ACTIVE]
            S[st.PS_ACTIVE], S[st.PS_IDLE] = B[st.PS_IDLE], B[st.PS_ACTIVE]

    def make_plants(self) -> None:
        """Make every gear's plant now (otherwise each is made at its first use), each resolving its compiled
        step, so that a real-time tick never pays for it."""
        for rail in self.rails.values():
            for gear in (rail.minus, rail.plus):
                if gear not in rail.plants:
                    plant = Plant(self.params[gear], "up", alignment=self.alignment, trace=False)
                    rail.plants[gear] = plant
                rail.plants[gear].load_kernels()

    def _place(self, rail: Rail, gear: str, shaft_speed: float | None = None) -> Plant:
        """``gear``'s plant (made at its first use) with its gear free at the speed of its shaft (the drum's
        unless given) and the sleeve at rest in neutral."""
        plant = rail.plants.get(gear)
        if plant is None:
            plant = Plant(self.params[gear], "up", alignment=self.alignment, trace=False)
            rail.plants[gear] = plant
        plant.resume(self._steps * self.dt)
        S, p = plant.S, plant.params
        S[st.POSITION] = S[st.VELOCITY] = 0.0
        S[st.P_ACTIVE] = S[st.P_IDLE] = S[st.PS_ACTIVE] = S[st.PS_IDLE] = p.exhaust_pressure
        sign = idler(gear)
        hub = self.output_speed
        shaft = self.engine_speed if shaft_speed is None else shaft_speed
        gear_speed = sign * shaft / p.target_ratio
        S[st.HUB_SPEED] = hub
        S[st.ENGINE_SPEED] = sign * self.engine_speed
        S[st.SLIP] = gear_speed - hub
        S[st.TOOL_SPEED] = gear_speed - hub
        return plant

    def _drive(self, plant: Plant, gear: str) -> None:
        plant.set_drive(self.output_speed, None)
        plant.S[st.ENGINE_SPEED] = idler(gear) * self.engine_speed  # the drum seen through the idler

    def _take_shaft(self, rail: Rail) -> None:
        """``rail``'s plant, frozen while another carried the shaft, takes the shaft's speed now (its free
        gear turns with the shaft), the sleeve's and the cylinders' state kept."""
        assert rail.side is not None
        plant = rail.plants[rail.side]
        sign = idler(rail.side)
        gear_speed = sign * self.shaft_speed(rail.shaft) / plant.params.target_ratio
        self._drive(plant, rail.side)
        plant.S[st.SLIP] = plant.S[st.TOOL_SPEED] = gear_speed - plant.S[st.HUB_SPEED]

    def _at_rest(self, plant: Plant, slip_before: float | None) -> bool:
        """The sleeve stopped in neutral or at full travel, the pressures down, and — if it carries its
        shaft (``slip_before`` given) — a free gear's slip settled: a plant that does not carry its shaft
        does not integrate it, the shaft's carrier does."""
        S, p = plant.S, plant.params
        limit = REST_PRESSURE_FRACTION * p.supply_pressure
        pressures = (S[st.P_ACTIVE], S[st.P_IDLE], S[st.PS_ACTIVE], S[st.PS_IDLE])
        if abs(S[st.VELOCITY]) > REST_SPEED or any(abs(x - p.exhaust_pressure) > limit for x in pressures):
            return False
        if plant.M[st.LOCKED] == 1:
            return bool(S[st.POSITION] >= p.full_travel - 1e-4)
        settled = slip_before is None or abs(float(S[st.SLIP]) - slip_before) < REST_SLIP_CHANGE
        return bool(abs(S[st.POSITION]) < NEUTRAL_WINDOW and settled)

    # -- outputs ---------------------------------------------------------------------------------------
    def shaft_speed(self, shaft: str) -> float:
        """An input shaft's speed, rad/s: through its engaged gear, else the engine's behind a closed clutch,
        else its carrier's gear's."""
        gear = self.engaged_gears()[shaft]
        if gear is not None:
            sign = idler(gear)
            return sign * self.output_speed * self.params[gear].target_ratio
        if self.driving == shaft:
            return self.engine_speed
        carrier = self.carrier[shaft]
        rail = self.rails[carrier] if carrier is not None else None
        if rail is None or rail.side is None:
            return self.engine_speed  # never worked on: dragged to the drum's speed
        plant = rail.plants[rail.side]
        sign = idler(rail.side)
        return sign * float(plant.S[st.HUB_SPEED] + plant.S[st.SLIP]) * plant.params.target_ratio

    def engaged_gears(self) -> dict[str, str | None]:
        """Each shaft's engaged gear (None: none)."""
        out: dict[str, str | None] = {}
        for shaft, rails in SHAFTS.items():
            gears = [g for g in (self.rails[r].engaged for r in rails) if g is not None]
            out[shaft] = gears[0] if gears else None
        return out

    def position_mm(self, rail: str) -> float:
        return self.rails[rail].position * 1e3
