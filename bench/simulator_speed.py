"""Benchmark: how fast the fleet simulator steps, with ten vehicles (a speed target, so not a test).

The executive runs the simulator at up to 600x real time with 1 s steps: 600 steps per real second,
so one step must take far below 1/600 s. The target here is 20 times below it (1/12000 s per
step), leaving the event loop and the store their time. Plans a 24-task, 10-vehicle mission with the
fleet engine, runs it to the end in a realistic sea, and prints the figures; the exit status is 1
when a task was not delivered, or, with --strict, when the target is missed (on a quiet machine:
a loaded one makes every step slower).

    .venv/bin/python bench/simulator_speed.py --strict   # or: make bench-sim
    .venv/bin/python bench/simulator_speed.py --repeat 5 --seed 2
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "backend"))

from conftest import random_mission  # noqa: E402
from pierside.core.planner import plan_mission  # noqa: E402
from pierside.execution.simulator import FleetSimulator  # noqa: E402
from pierside.models.mission import Mission  # noqa: E402

TARGET_S_PER_STEP = 1.0 / 600 / 20


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs of the same plan (the best and median are shown)")
    ap.add_argument("--seed", type=int, default=1, help="the sea's seed")
    ap.add_argument("--strict", action="store_true", help="exit 1 when the per-step target is missed")
    args = ap.parse_args(argv)
    mission = Mission.model_validate(random_mission(24, 10, 3, battery_wh=2000, side_m=4000))
    plan = plan_mission(mission, engine="fleet", time_limit_s=2.0).plan
    if plan.status != "solved":
        print(f"the mission was not solved: {plan.message}")
        return 1
    per_step: list[float] = []
    ok = True
    for _ in range(max(1, args.repeat)):
        sim = FleetSimulator(plan, mission, sea="realistic", seed=args.seed, dt=1.0)
        t0 = time.perf_counter()
        sim.run()
        elapsed = time.perf_counter() - t0
        per_step.append(elapsed / (sim.t / sim.dt))
        ok &= sim.delivered() == {t.id for t in mission.tasks}
    best, med = min(per_step), statistics.median(per_step)
    print(f"simulator, 10 vehicles, 24 tasks, {sim.t / sim.dt:.0f} steps of 1 s, {len(per_step)} run(s)")
    print(f"  per step: best {best * 1e6:.1f} µs, median {med * 1e6:.1f} µs; target < {TARGET_S_PER_STEP * 1e6:.1f} µs")
    print(f"  target {'met' if best < TARGET_S_PER_STEP else 'MISSED'}; every task delivered: {'yes' if ok else 'NO'}")
    return 0 if ok and (best < TARGET_S_PER_STEP or not args.strict) else 1


if __name__ == "__main__":
    sys.exit(main())
