"""An exact makespan optimum for small missions (CP-SAT), to calibrate the bound and the search.

The model is the fleet engine's (`backend/pierside/core/engines/fleet/exact.py`): CP-SAT's best
and its proven bound; OPTIMAL means the makespan is the optimum of the engine's routing model
(waits at shared places, which the decoder adds, are not in it).

    .venv/bin/python bench/exact.py t20v3-s1 --time-limit 60
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "backend"))

from pierside.core.engines.fleet.exact import exact_makespan  # noqa: E402, F401  (bench/run.py imports it from here)
from pierside.core.engines.fleet.model import FleetModel  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    import missions as bench_missions

    from pierside.core.instance import compile_mission
    from pierside.models.mission import Mission

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="+")
    ap.add_argument("--time-limit", type=float, default=60.0)
    args = ap.parse_args(argv)
    for name in args.missions:
        m = bench_missions.suite([name])[name]
        model = FleetModel.from_instance(compile_mission(Mission.model_validate(m)))
        print(name, exact_makespan(model, args.time_limit), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
