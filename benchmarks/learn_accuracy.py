"""How well the hub-contact position learn (RoutineControl 0x0203) finds the plant's geometry, for
docs/physics.md.

    python benchmarks/learn_accuracy.py [learn.lead_ms=5 …]

For each clutch and chamfer alignment, a rig in process: the learn started from neutral with udsoncan as the
tester, its results against the parameter file's X₀ (cone_contact_mm) and X_C (hub_contact_mm). Simulated
time, so the figures are the same on any machine.
"""

from __future__ import annotations

import dctsim
from dctsim.ecu import learn
from dctsim.plant import load_params
from dctsim.plant.params import CLUTCH_FILES

ALIGNMENTS = (0.1, 0.25, 0.5, 0.75, 0.9)


def one(clutch: str, alignment: float, cal: dict) -> tuple[int, float, float, float]:
    with dctsim.Rig(clutch=clutch, shift="up", alignment=alignment, cal=cal) as rig:
        rig.step(20)
        tester = rig.diag
        tester.change_session(3)
        tester.unlock_security_access(1)
        tester.start_routine(0x0203)
        start = rig.now
        while True:
            rig.step(10)
            record = tester.get_routine_result(0x0203).service_data.routine_status_record
            if record[0] != learn.RUNNING:
                break
        ring = int.from_bytes(record[1:3], "big") / 1e3
        hub = int.from_bytes(record[3:5], "big") / 1e3
        return record[0], ring, hub, rig.now - start


def main() -> None:
    import sys

    cal = dict(arg.split("=", 1) for arg in sys.argv[1:])  # KEY=VALUE: another calibration to try
    cal = {k: float(v) for k, v in cal.items()}
    print("clutch  alignment  status  ring mm (X₀)  hub mm (X_C)  hub − X_C  learn ms")
    for clutch in ("dry", "wet"):
        p = load_params(CLUTCH_FILES[clutch])
        x0, xc = p.cone_contact * 1e3, p.hub_contact * 1e3
        for a in ALIGNMENTS:
            status, ring, hub, took = one(clutch, a, cal)
            print(
                f"{clutch:6s}  {a:9.2f}  {status:6d}  {ring:6.3f} ({x0:.1f})  {hub:6.3f} ({xc:.1f})"
                f"  {hub - xc:+9.3f}  {took * 1e3:8.0f}"
            )


if __name__ == "__main__":
    main()
