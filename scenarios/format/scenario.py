"""Scenario files (TOML): what to run — the plant case, the TCU strategy, the timed requests, bus and clock.

::

    name = "wet_up_open_loop_a0.25"
    description = "Table 3: wet clutch, up-shift, open loop, θ_H < δ/2"
    [plant]
    clutch = "wet"            # embedded parameter set, or params = "my_params.toml" (relative to this file)
    shift = "up"              # up (3rd engaged) or down (5th engaged)
    alignment = 0.25          # θ_H/δ in [0, 1)
    set = { "hydraulics.supply_bar" = 16.0 }   # parameter overrides
    [ecu]
    strategy = "open-loop"    # open-loop, sleeve-override, excitation-trigger
    calibration = "cal.toml"  # optional; set = { "override.max_retries" = 2 }
    [run]
    clock = "lockstep"        # lockstep or realtime
    timing = "production"     # TCU and gearbox timeouts: production, or sil (real time on a desktop OS)
    bus = "local"             # local (start our bus) or any --bus value
    max_ms = 400              # the run ends here at the latest
    settle_ms = 10            # after the last step completes
    [[sequence]]              # requests, in order
    request = "engage"        # engage, disengage or none
    gear = 4
    at_ms = 0                 # not before this time …
    after_ms = 0              # … and this long after the previous step completed
    alignment = 0.6           # engage only: θ_H/δ for this engagement (default: the 1st [plant]'s,
                              # later ones where the slip has turned the gear)
    output_rpm = 2500         # the vehicle side changes with the step: output shaft speed …
    ramp_ms = 200             # … reached over this long (default at once)
    engaged_gear = 5          # … and the gear engaged on the other input shaft (3, 5; 0 = neutral)
    [[fault]]                       # faults injected on a sender's frames (scenarios.nodes.faults)
    kind = "drop"                   # drop, delay, corrupt, freeze_counter, skip_counter, stuck,
                                    # out_of_range, kill
    message = "GBX_SleevePosition"  # the frames it acts on (kill: node = "TCU" instead)
    from_ms = 60                    # active in [from_ms, to_ms) of the sender's clock
    to_ms = 200                     # default: to the end
    delay_ms = 5                    # delay: how long each frame is held back
    byte = 2                        # corrupt: which payload byte is inverted (default 2)
    signal = "SleevePosition"       # stuck / out_of_range: which signal
    value = 25.0                    # out_of_range: the value sent (may lie outside the DBC range)
    skip = 3                        # skip_counter: extra counter steps per frame (default 3)
    [expect]                        # checked after the run; the run's exit status says whether they held
    fault_code = "SleeveSignalTimeout"   # the TCU logs this fault (DBC choice of TCU_SyncStatus.FaultCode)
    detected_within_ms = 10              # … at most this long after from_ms; [4.5, 7]: no sooner and
                                         # no later (lockstep is exact: a window catches early ones too)
    final_state = "SafeState"            # TCU state at the end (DBC choice of SyncState)
    final_fault = "SleeveSignalTimeout"  # TCU's fault at the end (fault_code: one logged at any time)
    fault_sequence = ["SleeveSignalTimeout"]  # the faults logged, each once in order of first occurrence
    vented_within_ms = 40                # the plant vents (both cylinders < 10 % supply): at most / window
    engaged = false                      # whether the first engagement completed
    dtc = { P1712 = ["confirmedDTC"] }   # each DTC and the status bits it must have set at the end
    dtc_absent = ["P1714"]               # DTCs that must not have failed

A scenario of the **whole gearbox** has a ``[gearbox]`` section instead of ``[[sequence]]`` (its format is
in :mod:`scenarios.format.gearbox`): the drive — start gear, output speed, the idle shaft's pre-selected
gear, each rail's strategy, the pedal and output speed's steps and the driver's requests. ``[plant]`` takes
``clutch``, ``alignment``, ``params`` and ``set`` (for every gear's synchroniser), ``[ecu]`` the strategy of
every rail not named in ``[gearbox] strategies`` and the calibration, ``[run]`` everything but
``settle_ms`` (the drive lasts ``max_ms``). Its faults act on the gearbox's messages (``TCU_RailCmd``,
``GBX_RailPositions`` …) and on a rail (``kind = "seize"``, ``rail = "6/R"``: its fork seizes where it is);
its ``[expect]`` takes ``fault_code`` (a ``TCU_GearboxStatus.Fault`` name: the layer's faults and each
rail's) with ``detected_within_ms``, ``vented_within_ms``, ``dtc``, ``dtc_absent``, and::

    shifts = ["2", "3"]                  # the clutch swaps, in order
    engaged_by_ms = { "2" = 120 }        # each gear engaged (its sleeve interlocked) by then
    final_gears = { odd = "3", even = "2" }   # engaged at the end ("none": neutral)
    faults = ["RailNotInNeutral"]        # the faults logged, exactly ([]: none)
    rail_state = { "2/4" = "SafeState" } # a rail's controller state at the end
    engagement_ms = { "2/4" = [40, 150] }   # every engagement of the rail takes this long (the TCU's time)

Every field is checked on load; a mistake raises :class:`ScenarioError` naming the file and the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dctsim.ecu.strategies import STRATEGIES
from dctsim.ground.errors import ScenarioError
from dctsim.ground.inputs import read_toml
from dctsim.scenarios.format.checks import fail, known, name_of_file, one_of, plain_name, section, take
from dctsim.scenarios.format.faults import parse_faults
from dctsim.scenarios.format.gearbox import parse_drive
from dctsim.scenarios.format.sections import parse_expect, parse_steps
from dctsim.scenarios.format.spec import Drive, Expect, Fault, Step, Value

SCENARIO_DIR = Path(__file__).parents[1] / "files"
CLOCKS = ("lockstep", "realtime")
TIMINGS = ("production", "sil")

__all__ = ["CLOCKS", "SCENARIO_DIR", "Scenario", "ScenarioError", "load_scenario", "shipped_scenarios"]


@dataclass(frozen=True)
class Scenario:
    """What to run. ``param_set`` / ``calibration_set``: overrides of the plant parameters and the TCU
    calibration, key → value in the file's units (``{"hydraulics.supply_bar": 16.0}``). ``configuration``:
    ``single`` (the paper's synchroniser; ``steps`` its requests) or ``gearbox`` (the whole gearbox; ``drive``
    what its vehicle does)."""

    name: str
    description: str = ""
    clutch: str = "wet"
    shift: str = "up"
    alignment: float = 0.25
    params: Path | None = None
    param_set: dict[str, Value] = field(default_factory=dict)
    strategy: str = "open-loop"
    calibration: Path | None = None
    calibration_set: dict[str, Value] = field(default_factory=dict)
    clock: str = "lockstep"
    #: "production" timeouts, or "sil": tolerant ones for real time on a desktop OS (docs/calibration.md)
    timing: str = "production"
    bus: str = "local"
    max_s: float = 0.4
    settle_s: float = 0.01
    steps: tuple[Step, ...] = (Step("engage"),)
    faults: tuple[Fault, ...] = ()
    expect: Expect | None = None
    path: Path | None = None
    configuration: str = "single"
    drive: Drive | None = None

    @property
    def gearbox(self) -> bool:
        """The whole gearbox's scenario (else the single synchroniser's)."""
        return self.configuration == "gearbox"

    def with_(self, **changes: Any) -> Scenario:
        return replace(self, **changes)

    def alignments(self) -> tuple[float | None, ...]:
        """θ_H/δ for each engage step in order (the first defaults to ``alignment``, later ones to None)."""
        engages = [s for s in self.steps if s.request == "engage"] or [Step("engage")]
        first = engages[0].alignment if engages[0].alignment is not None else self.alignment
        return (first, *(s.alignment for s in engages[1:]))


#: a run's length at most, ms (a week: the longest soak worth one run)
MAX_RUN_MS = 7 * 24 * 3600e3


def _run_length(ms: float) -> str | None:
    if not math.isfinite(ms) or ms <= 0:
        return "must be > 0 and finite"
    if ms > MAX_RUN_MS:
        return f"must be at most {MAX_RUN_MS:.0f} (a week)"
    return None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file. Relative ``params``/``calibration`` paths are relative to it."""
    path = Path(path)
    doc = read_toml(path, ScenarioError, "scenario")
    gearbox = "gearbox" in doc
    top = {"name", "description", "plant", "ecu", "run", "fault", "expect"}
    known(doc, top | ({"gearbox"} if gearbox else {"sequence"}), path, "")
    plant, ecu, run = (section(doc, k, path) for k in ("plant", "ecu", "run"))
    plant_keys = {"clutch", "alignment", "params", "set"}
    run_keys = {"clock", "timing", "bus", "max_ms"}
    known(plant, plant_keys if gearbox else plant_keys | {"shift"}, path, "plant")
    known(ecu, {"strategy", "calibration", "set"}, path, "ecu")
    known(run, run_keys if gearbox else run_keys | {"settle_ms"}, path, "run")

    def rel(value):
        p = Path(value)
        return p if p.is_absolute() else path.parent / p

    params = take(plant, "params", str, path, "plant")
    param_set = take(plant, "set", dict, path, "plant", {})
    for key, value in param_set.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            fail(path, f"plant.set.{key}", f"expected a number or a name, got {value!r}")
    cal_set = take(ecu, "set", dict, path, "ecu", {})
    configuration = "gearbox" if gearbox else "single"
    max_s = take(run, "max_ms", float, path, "run", 400.0, _run_length) * 1e-3
    return Scenario(
        name=take(doc, "name", str, path, "", path.stem, plain_name) if "name" in doc else name_of_file(path),
        description=take(doc, "description", str, path, "", ""),
        clutch=take(plant, "clutch", str, path, "plant", "wet", one_of(("wet", "dry"))),
        shift=take(plant, "shift", str, path, "plant", "up", one_of(("up", "down"))),
        alignment=take(
            plant,
            "alignment",
            float,
            path,
            "plant",
            0.25,
            lambda v: None if 0 <= v < 1 else f"{v} is outside [0, 1) (θ_H/δ)",
        ),
        params=rel(params) if params else None,
        param_set=dict(param_set),
        strategy=take(ecu, "strategy", str, path, "ecu", "open-loop", one_of(STRATEGIES)),
        calibration=rel(take(ecu, "calibration", str, path, "ecu")) if "calibration" in ecu else None,
        calibration_set=dict(cal_set),
        clock=take(run, "clock", str, path, "run", "lockstep", one_of(CLOCKS)),
        timing=take(run, "timing", str, path, "run", "production", one_of(TIMINGS)),
        bus=take(run, "bus", str, path, "run", "local", lambda v: None if v.strip() else "empty"),
        max_s=max_s,
        settle_s=take(run, "settle_ms", float, path, "run", 10.0, lambda v: None if v >= 0 else "must be ≥ 0")
        * 1e-3,
        steps=() if gearbox else parse_steps(doc, path),
        faults=parse_faults(doc, path, configuration),
        expect=parse_expect(doc, path, configuration),
        path=path,
        configuration=configuration,
        drive=parse_drive(doc, path, max_s * 1e3) if gearbox else None,
    )


def shipped_scenarios(subdir: str | None = None) -> list[Path]:
    """The scenario files that ship with dctsim (``table3/`` holds the paper's 36 cases, ``drive/`` the whole
    gearbox's drives, ``gearbox/`` its fault scenarios; ``sweeps/`` holds sweep files, not scenarios)."""
    root = SCENARIO_DIR / subdir if subdir else SCENARIO_DIR
    others = {"sweeps"} - {subdir}
    return sorted(p for p in root.rglob("*.toml") if not others & set(p.relative_to(SCENARIO_DIR).parts))
