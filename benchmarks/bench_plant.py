"""Speed of the plant and of `dctsim table3` — prints figures, asserts nothing (docs/benchmarks.md).

    python benchmarks/bench_plant.py

Real-time factor = simulated time / CPU time on one core, for the plant alone (1 ms command ticks, as
the batch runner drives it) and for the whole batch loop (plant + TCU + codec with E2E on every frame).
"""

import statistics
import time

from dctsim.plant import Plant, load_params
from dctsim.scenarios.run.batch import run_engagement
from dctsim.scenarios.studies.table3 import run_table3


def plant_alone(params, shift, alignment, sim_time=0.1):
    plant = Plant(params, shift, alignment, trace=False)
    plant.command(active=True)
    start = time.process_time()
    for k in range(1, round(sim_time / 1e-3) + 1):
        plant.advance_to(k * 1e-3)
    return sim_time / (time.process_time() - start)


def main():
    params = load_params(clutch="wet")
    run_table3()  # warm the JIT cache
    factors = [plant_alone(params, "up", 0.25) for _ in range(20)]
    print(
        f"plant alone, 0.1 s wet up-shift at {params.step * 1e6:g} µs steps: "
        f"{statistics.median(factors):.0f}× faster than real time (median of 20; min {min(factors):.0f}×)"
    )
    fine = load_params(clutch="wet", overrides={"numerics.step_us": 0.5})
    print(
        "same at 0.5 µs steps (the convergence check): "
        f"{statistics.median(plant_alone(fine, 'up', 0.25) for _ in range(5)):.0f}×"
    )
    loops = []
    for _ in range(10):
        start = time.process_time()
        r = run_engagement(params, "up", 0.25, "open-loop")
        loops.append(r.duration_ms * 1e-3 / (time.process_time() - start))
    print(f"batch loop (plant + TCU + codec + E2E): {statistics.median(loops):.0f}× faster than real time")
    times = []
    for _ in range(5):
        start = time.perf_counter()
        run_table3()
        times.append(time.perf_counter() - start)
    print(
        f"dctsim table3 (36 engagements, warm JIT cache): {statistics.median(times):.2f} s wall (median of 5)"
    )


if __name__ == "__main__":
    main()
