"""TCU calibration: thresholds and timings in a TOML file, validated on load (nothing is a code constant)."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path

from dctsim.ground.errors import CalibrationError
from dctsim.ground.inputs import read_toml

DEFAULT_CALIBRATION = Path(__file__).with_name("calibration.toml")
#: the SIL timing profile, an overlay on any calibration: input timeouts a desktop OS meets in real time
#: (production: 5 cycles). ``[run] timing = "sil"`` (``--timing sil``) applies it
SIL_TIMING: dict[str, int] = {"monitoring.input_timeout_cycles": 50}


#: every calibration key ("section.name") → (Calibration attribute, low, high, whole number); the table of
#: docs/calibration.md states them for users (and the tests hold the two together)
KEYS: dict[str, tuple[str, float, float, bool]] = {
    "task.fast_period_ms": ("fast_period_ms", 1, 100, True),
    "task.slow_period_ms": ("slow_period_ms", 1, 1000, True),
    "position.hub_zone_mm": ("hub_zone_mm", 0.1, 39.9, False),
    "position.engaged_mm": ("engaged_mm", 0.2, 40, False),
    "position.neutral_window_mm": ("neutral_window_mm", 0.01, 10, False),
    "position.velocity_span_ms": ("velocity_span_ms", 1, 100, True),
    "override.stop_speed_mm_s": ("stop_speed_mm_s", 0.0, 1000, False),
    "override.stop_hold_ms": ("stop_hold_ms", 0, 1000, True),
    "override.reversal_speed_mm_s": ("reversal_speed_mm_s", 0.0, 5000, False),
    "override.retract_margin_mm": ("retract_margin_mm", 0.0, 20, False),
    "override.retract_lead_ms": ("retract_lead_ms", 0.0, 50, False),
    "override.max_retries": ("max_retries", 0, 15, True),
    "excitation.trigger_mm": ("excitation_trigger_mm", 0.0, 40, False),
    "disengage.release_mm": ("disengage_release_mm", 0.02, 40, False),
    "disengage.kick_ms": ("disengage_kick_ms", 1, 100, True),
    "disengage.rest_speed_mm_s": ("rest_speed_mm_s", 0.0, 1000, False),
    "disengage.rest_hold_ms": ("rest_hold_ms", 1, 1000, True),
    "monitoring.engagement_timeout_ms": ("engagement_timeout_ms", 10, 100000, True),
    "monitoring.input_timeout_cycles": ("input_timeout_cycles", 1, 1000, True),
    "monitoring.disengagement_timeout_ms": ("disengagement_timeout_ms", 10, 100000, True),
    "monitoring.engagement_retries": ("engagement_retries", 0, 10, True),
    "e2e.max_delta_counter": ("e2e_max_delta", 1, 14, True),
    "e2e.error_debounce": ("e2e_error_debounce", 1, 100, True),
    "e2e.ok_debounce": ("e2e_ok_debounce", 1, 100, True),
    "plausibility.position_min_mm": ("position_min_mm", -40, 0, False),
    "plausibility.position_max_mm": ("position_max_mm", 0, 40, False),
    "plausibility.max_speed_mm_s": ("max_speed_mm_s", 10, 100000, False),
    "plausibility.pressure_min_bar": ("pressure_min_bar", -5, 0, False),
    "plausibility.pressure_max_bar": ("pressure_max_bar", 1, 400, False),
    "plausibility.debounce": ("plausibility_debounce", 1, 100, True),
    "stuck.push_bar": ("stuck_push_bar", 0.5, 100, False),
    "stuck.band_mm": ("stuck_band_mm", 0.001, 1, False),
    "stuck.time_ms": ("stuck_time_ms", 1, 10000, True),
    "stuck.ring_from_mm": ("stuck_ring_from_mm", 0.0, 39.8, False),
    "stuck.ring_to_mm": ("stuck_ring_to_mm", 0.05, 39.9, False),
    "stuck.chamfer_from_mm": ("stuck_chamfer_from_mm", 0.1, 40, False),
    "learn.creep_speed_mm_s": ("learn_creep_speed_mm_s", 1, 200, False),
    "learn.band_mm": ("learn_band_mm", 0.001, 1, False),
    "learn.following_error_mm": ("learn_following_error_mm", 0.01, 5, False),
    "learn.timeout_ms": ("learn_timeout_ms", 100, 100000, True),
    # the whole gearbox: the ratios the TCU knows (input shaft / gear speed), each range between its
    # neighbours' shipped values, and its shift schedule
    "gearbox.ratio_1": ("ratio_1", 2.5, 6.0, False),
    "gearbox.ratio_2": ("ratio_2", 1.6, 3.5, False),
    "gearbox.ratio_3": ("ratio_3", 1.1, 2.3, False),
    "gearbox.ratio_4": ("ratio_4", 0.9, 1.5, False),
    "gearbox.ratio_5": ("ratio_5", 0.74, 1.07, False),
    "gearbox.ratio_6": ("ratio_6", 0.62, 0.88, False),
    "gearbox.ratio_7": ("ratio_7", 0.3, 0.72, False),
    "gearbox.ratio_R": ("ratio_R", 2.0, 6.0, False),
    "preselect.max_sync_slip_rpm": ("max_sync_slip_rpm", 300, 10000, False),
    "schedule.up_idle_rpm": ("up_idle_rpm", 1300, 4000, False),
    "schedule.up_full_rpm": ("up_full_rpm", 3100, 9000, False),
    "schedule.down_idle_rpm": ("down_idle_rpm", 600, 1900, False),
    "schedule.down_full_rpm": ("down_full_rpm", 1200, 5400, False),
    "schedule.kick_down_pedal": ("kick_down_pedal", 0.5, 1.0, False),
}


@dataclass(frozen=True)
class Calibration:
    fast_period_ms: int
    slow_period_ms: int
    hub_zone_mm: float
    engaged_mm: float
    neutral_window_mm: float
    velocity_span_ms: int
    stop_speed_mm_s: float
    stop_hold_ms: int
    reversal_speed_mm_s: float
    retract_margin_mm: float
    retract_lead_ms: float
    max_retries: int
    excitation_trigger_mm: float
    disengage_release_mm: float
    disengage_kick_ms: int
    rest_speed_mm_s: float
    rest_hold_ms: int
    engagement_timeout_ms: int
    input_timeout_cycles: int
    disengagement_timeout_ms: int
    engagement_retries: int
    e2e_max_delta: int
    e2e_error_debounce: int
    e2e_ok_debounce: int
    position_min_mm: float
    position_max_mm: float
    max_speed_mm_s: float
    pressure_min_bar: float
    pressure_max_bar: float
    plausibility_debounce: int
    stuck_push_bar: float
    stuck_band_mm: float
    stuck_time_ms: int
    stuck_ring_from_mm: float
    stuck_ring_to_mm: float
    stuck_chamfer_from_mm: float
    learn_creep_speed_mm_s: float
    learn_band_mm: float
    learn_following_error_mm: float
    learn_timeout_ms: int
    ratio_1: float
    ratio_2: float
    ratio_3: float
    ratio_4: float
    ratio_5: float
    ratio_6: float
    ratio_7: float
    ratio_R: float
    max_sync_slip_rpm: float
    up_idle_rpm: float
    up_full_rpm: float
    down_idle_rpm: float
    down_full_rpm: float
    kick_down_pedal: float

    def ratio(self, gear: str) -> float:
        """The ratio of gear ``gear`` ("1" … "7", "R": its magnitude) the TCU works with."""
        return float(getattr(self, f"ratio_{gear}"))

    def sync_slip_limit_rpm(self, gear: str) -> float:
        """The most slip of the open clutch, once ``gear`` is synchronised (rpm at the input shaft), the TCU
        pre-selects ``gear`` at: 4th's limit × γ₄/γ_g — that clutch's drag reaches a gear ×γ_g, and its
        blocker turns the ring back only against so much (eq. 5)."""
        return self.max_sync_slip_rpm * self.ratio("4") / self.ratio(gear)


def _check(key: str, value, where: str):
    attr, lo, hi, integer = KEYS[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationError(f"{where}: {key} = {value!r}: must be a number")
    if integer and math.isfinite(float(value)) and float(value) != int(value):
        raise CalibrationError(f"{where}: {key} = {value!r}: must be a whole number")
    if not math.isfinite(float(value)) or not lo <= value <= hi:
        raise CalibrationError(f"{where}: {key} = {value!r}: outside [{lo:g}, {hi:g}]")
    return attr, (int(value) if integer else float(value))


@functools.lru_cache(maxsize=32)
def _file_values(path: str, mtime_ns: int, size: int) -> dict:
    """A calibration file's keys and values, cached while the file is unchanged (callers copy)."""
    doc = read_toml(path, CalibrationError, "calibration")
    flat = {}
    for section, body in doc.items():
        if not isinstance(body, dict):
            raise CalibrationError(f"{path}: {section!r}: expected a [section] of keys")
        for name, value in body.items():
            key = f"{section}.{name}"
            if key not in KEYS:
                raise CalibrationError(f"{path}: unknown key {key!r}")
            flat[key] = value
    return flat


def load_calibration(
    path: str | Path | None = None,
    overrides: Mapping[str, object] | None = None,
    where: str = "calibration override",
) -> Calibration:
    """Load and validate a calibration file (default: the embedded one); ``overrides`` maps key → value
    (``{"override.max_retries": 2}``), validated like the file; an error in one of them names ``where``
    (where they came from: ``--set``, ``Rig(cal=…)``), not the file."""
    path = Path(path) if path is not None else DEFAULT_CALIBRATION
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise CalibrationError(f"{path}: calibration file not found") from None
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read: {exc.strerror}") from None
    flat = dict(_file_values(str(path), stat.st_mtime_ns, stat.st_size))
    flat.update(overrides or {})
    values = {}
    for key, value in flat.items():
        if key not in KEYS:
            raise CalibrationError(f"{where}: unknown key {key!r}")
        attr, val = _check(key, value, where if overrides and key in overrides else str(path))
        values[attr] = val
    missing = [f.name for f in fields(Calibration) if f.name not in values]
    if missing:
        raise CalibrationError(f"{path}: missing {missing[0]}")
    return _related(Calibration(**values), f"{path} with {where}" if overrides else str(path))


def _related(cal: Calibration, where: str) -> Calibration:
    """``cal`` if its values hold together (the relations between keys), else a CalibrationError."""
    if not cal.hub_zone_mm < cal.engaged_mm:
        raise CalibrationError(f"{where}: position.hub_zone_mm must be below position.engaged_mm")
    for key in ("task.slow_period_ms", "position.velocity_span_ms"):  # both are counted in fast ticks
        if getattr(cal, KEYS[key][0]) % cal.fast_period_ms:
            raise CalibrationError(f"{where}: {key} must be a whole multiple of task.fast_period_ms")
    if not cal.neutral_window_mm < cal.disengage_release_mm:
        raise CalibrationError(f"{where}: disengage.release_mm must be above position.neutral_window_mm")
    if not cal.stuck_ring_from_mm < cal.stuck_ring_to_mm < cal.stuck_chamfer_from_mm:
        raise CalibrationError(
            f"{where}: stuck.ring_from_mm < stuck.ring_to_mm < stuck.chamfer_from_mm must hold"
        )
    ratios = [cal.ratio(g) for g in "1234567"]
    if any(low <= high for low, high in itertools.pairwise(ratios)):
        raise CalibrationError(f"{where}: gearbox.ratio_1 … ratio_7 must fall from 1st to 7th")
    for pedal in ("idle", "full"):
        if not getattr(cal, f"down_{pedal}_rpm") < getattr(cal, f"up_{pedal}_rpm"):
            raise CalibrationError(
                f"{where}: schedule.down_{pedal}_rpm must be below schedule.up_{pedal}_rpm (the hysteresis)"
            )
    return cal


def recalibrated(cal: Calibration, values: Mapping[str, object], where: str = "calibration") -> Calibration:
    """``cal`` with ``values`` (key → value, as in a file) in place of its own, validated like a file: each
    value in its range, and the relations between keys (a CalibrationError names the first that fails)."""
    changes = {}
    for key, value in values.items():
        if key not in KEYS:
            raise CalibrationError(f"{where}: unknown key {key!r}")
        attr, checked = _check(key, value, where)
        changes[attr] = checked
    return _related(dataclasses.replace(cal, **changes), where)
