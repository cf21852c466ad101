"""The three synchroniser control strategies of the seed paper, as hooks of the state machine.

Each strategy sees only what the TCU senses (sleeve position and its estimated velocity, time) and
may change the state or ask for the excitation tool. None of them knows the chamfer alignment, the
slip or the plant's phase.
"""

from __future__ import annotations

from dctsim.ecu.calibration import Calibration
from dctsim.ecu.clock import elapsed_us
from dctsim.ecu.states import SyncState
from dctsim.ground.errors import StrategyError

STRATEGIES = ("open-loop", "sleeve-override", "excitation-trigger")


class OpenLoop:
    """Energise the active solenoid on Engage and hold it until the sleeve is engaged (paper §2.2, first
    para)."""

    name = "open-loop"
    code = 0

    def __init__(self, cal: Calibration):
        self.cal = cal

    def reset(self) -> None:
        pass

    def in_hub_zone(self, ctl, t: float) -> SyncState:
        """Called every fast task while in HUB_ZONE; returns the next state."""
        return SyncState.HUB_ZONE

    def excitation(self, ctl) -> bool:
        return False


class SleeveOverride(OpenLoop):
    """Sleeve-position override (paper §2.2, Fig. 5): armed in the hub-contact zone; on the sleeve
    stopping or reversing there, release the active cylinder and pressurise the idle one until the
    sleeve is clear of the hub, then re-engage. At most ``max_retries`` overrides per engagement."""

    name = "sleeve-override"
    code = 1

    def __init__(self, cal: Calibration):
        super().__init__(cal)
        self._stopped_since: float | None = None  # the sleeve stopped in the hub zone at (s)

    def reset(self) -> None:
        self._stopped_since = None

    def in_hub_zone(self, ctl, t: float) -> SyncState:
        cal = self.cal
        v = ctl.velocity_mm_s
        if v is None or ctl.override_count >= cal.max_retries:
            return SyncState.HUB_ZONE
        if v < -cal.reversal_speed_mm_s:
            return self._trigger(ctl)
        if abs(v) < cal.stop_speed_mm_s:
            if self._stopped_since is None:
                self._stopped_since = t
            if elapsed_us(t, self._stopped_since) >= cal.stop_hold_ms * 1000:
                return self._trigger(ctl)
        else:
            self._stopped_since = None
        return SyncState.HUB_ZONE

    def _trigger(self, ctl) -> SyncState:
        self._stopped_since = None
        ctl.override_count += 1
        return SyncState.OVERRIDE_RETRACT


class ExcitationTrigger(OpenLoop):
    """Excitation trigger (paper §3): switch the tool's inertia in when the sleeve reaches the
    hub-contact zone (eq. 13's x ≥ X_C, as the TCU senses it), out again once engaged.

    Latched: a sleeve thrown back below the trigger by the chamfer keeps the tool in. Chattering the inertia
    step as the sleeve crosses the trigger would pump energy into the tool (each step in at speed adds
    ½·ΔI·θ̇_C² under eq. 13's velocity-continuous reading)."""

    name = "excitation-trigger"
    code = 2

    def __init__(self, cal: Calibration):
        super().__init__(cal)
        self._latched = False  # the tool is switched in until engaged

    def reset(self) -> None:
        self._latched = False

    def excitation(self, ctl) -> bool:
        if ctl.state not in (SyncState.ENGAGING, SyncState.HUB_ZONE):
            return False
        if ctl.position_mm is not None and ctl.position_mm >= self.cal.excitation_trigger_mm:
            self._latched = True
        return self._latched


def make_strategy(name: str, cal: Calibration):
    for cls in (OpenLoop, SleeveOverride, ExcitationTrigger):
        if cls.name == name:
            strategy = cls(cal)
            strategy.reset()
            return strategy
    raise StrategyError(f"unknown strategy {name!r}: choose one of {', '.join(STRATEGIES)}")
