"""Run time of every hard case of issue 6 (tests/test_hard_cases.py), with CVODES-BDF and CVODES-Adams.

Each case (its scene, manoeuvre and checks are defined once, in ``tests/test_hard_cases.py``) is run with both
integrators at the default tolerances (rtol 1e-8, atol 1e-10); the wall time is that of the verifying simulation
(the design and, for the cases that compare against a reference run, that reference are not counted). The table
gives the result (solver status, checks, the validity statement, the key numbers), the steps and the time of each
method, and which is faster. The tests use the method marked in ``CASES`` (the faster one, BDF where stiff).

    python scripts/bench_hard_cases.py [--json docs/bench_hard_cases.json] [--only NAME ...] [--method adams]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import sys
import time
from datetime import date
from pathlib import Path

import casadi

ROOT = Path(__file__).resolve().parents[1]


def _cases_module():
    spec = importlib.util.spec_from_file_location("hard_cases", ROOT / "tests" / "test_hard_cases.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["hard_cases"] = module
    spec.loader.exec_module(module)
    return module


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the results as JSON")
    ap.add_argument("--only", nargs="*", default=None, help="case names (default: all)")
    ap.add_argument("--method", nargs="*", default=["cvodes", "adams"], help="integrators (cvodes, adams, idas)")
    args = ap.parse_args()
    hc = _cases_module()
    names = args.only or list(hc.CASES)
    rows, failures = [], 0
    print(f"# hard cases, {date.today()}, Python {platform.python_version()}, CasADi {casadi.__version__}, "
          f"{platform.machine()}")
    print("| case | level | result | validity | " + " | ".join(f"{m} steps | {m} s" for m in args.method)
          + " | faster | tests use |")
    print("|---|---|---|---|" + "---|---|" * len(args.method) + "---|---|")
    for name in names:
        runs = {}
        for method in args.method:
            start = time.perf_counter()
            try:
                res = hc.run_case(name, method)
            except Exception as exc:      # a case that raises is a failure to report, not to hide
                runs[method] = {"error": f"{type(exc).__name__}: {exc}", "total_s": time.perf_counter() - start}
                failures += 1
                continue
            runs[method] = {"success": res.success, "message": res.message, "nsteps": res.nsteps,
                            "wall_time_s": res.wall_time_s, "total_s": time.perf_counter() - start,
                            "checks_ok": res.ok, "failed_checks": res.failed_checks(),
                            "checks": [str(c) for c in res.checks], "validity": res.validity,
                            "summary": res.summary, "level": res.level, "extra": res.extra}
            failures += 0 if (res.success and res.ok) else 1
        good = {m: r for m, r in runs.items() if "error" not in r}
        first = next(iter(good.values()), {})
        faster = min(good, key=lambda m: good[m]["wall_time_s"]) if good else "-"
        if not good:
            result = "; ".join(r["error"] for r in runs.values())
        else:
            status = "ok" if all(r["success"] and r["checks_ok"] for r in good.values()) else "FAILED: " + "; ".join(
                f"{m}: {r['message']} {r['failed_checks']}" for m, r in good.items()
                if not (r["success"] and r["checks_ok"]))
            result = f"{status}; {first['summary']}"
        cells = []
        for m in args.method:
            r = runs.get(m, {})
            cells += ([str(r["nsteps"]), f"{r['wall_time_s']:.3g}"] if "nsteps" in r else ["error", "-"])
        print(f"| {name} | {first.get('level', '-')} | {result} | {first.get('validity', '-')} | "
              + " | ".join(cells) + f" | {faster} | {hc.CASES[name].method} |", flush=True)
        rows.append({"case": name, "runs": runs, "faster": faster, "tests_use": hc.CASES[name].method,
                     "slow_in_tests": hc.CASES[name].slow})
    if args.json:
        Path(args.json).write_text(json.dumps({"date": str(date.today()), "python": platform.python_version(),
                                               "casadi": casadi.__version__, "cases": rows}, indent=2,
                                              default=lambda o: o.item() if hasattr(o, "item") else str(o)) + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
