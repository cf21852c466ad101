"""dctsim: a CAN-connected virtual DCT transmission ECU and the synchroniser plant it controls.

The public API, for scripts and tests::

    import dctsim

    result = dctsim.simulate("wet", "up", 0.25, "sleeve-override")      # one engagement, batch
    print(result.duration_ms, result.phases, result.sync_state)
    results = dctsim.run_batch("my_sequence.toml")                      # a scenario, batch
    run = dctsim.run("my_sequence.toml", out="out/")                    # processes on a bus (lockstep)
    scenario = dctsim.load_scenario("my_sequence.toml")                 # a Scenario (with_() to change it)
    codec = dctsim.Codec()                                              # the DBC: encode, decode, E2E
    with dctsim.Rig(clutch="wet", strategy="sleeve-override") as rig:   # a test drives the rig tick by tick
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=300)

Names: :func:`simulate`, :func:`run_batch`, :func:`run`, :func:`load_scenario`, :class:`Scenario`,
:class:`Step`, :class:`Codec`, :class:`EngagementResult`, :class:`RunResult`, :class:`Rig`, and the errors
:class:`DctsimError` (root), :class:`UserError` (bad input), :class:`RunFailure` (a run that could not
complete), :class:`WaitTimeout` and :class:`RigInvalid` (a real-time rig whose host fell behind);
:func:`kept_processes` (lockstep rigs within reuse each other's processes). The packages
underneath: ``dctsim.dbc`` (the bus contract), ``dctsim.plant`` (the gearbox),
``dctsim.ecu`` (the TCU), ``dctsim.scenarios`` (what to run and how). Importing ``dctsim`` is cheap: the
names load on first use.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from dctsim.ground.errors import DctsimError, RunFailure, UserError

try:
    __version__ = version("dctsim")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "unknown"

#: public name → the module that defines it (imported on first use)
_LAZY = {
    "simulate": "dctsim.api",
    "run_batch": "dctsim.api",
    "run": "dctsim.api",
    "load_scenario": "dctsim.scenarios.format",
    "Scenario": "dctsim.scenarios.format",
    "Step": "dctsim.scenarios.format",
    "Codec": "dctsim.dbc",
    "EngagementResult": "dctsim.scenarios.results",
    "RunResult": "dctsim.scenarios.results",
    "Rig": "dctsim.scenarios.rig.rig",
    "WaitTimeout": "dctsim.scenarios.rig.rig",
    "RigInvalid": "dctsim.scenarios.rig.rig",
    "kept_processes": "dctsim.scenarios.rig.kept",
}

__all__ = [
    "Codec",
    "DctsimError",
    "EngagementResult",
    "Rig",
    "RigInvalid",
    "RunFailure",
    "RunResult",
    "Scenario",
    "Step",
    "UserError",
    "WaitTimeout",
    "__version__",
    "kept_processes",
    "load_scenario",
    "run",
    "run_batch",
    "simulate",
]

if TYPE_CHECKING:
    from dctsim.api import run, run_batch, simulate
    from dctsim.dbc import Codec
    from dctsim.ground.errors import RigInvalid, WaitTimeout
    from dctsim.scenarios.format import Scenario, Step, load_scenario
    from dctsim.scenarios.results import EngagementResult, RunResult
    from dctsim.scenarios.rig.kept import kept_processes
    from dctsim.scenarios.rig.rig import Rig


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'dctsim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
