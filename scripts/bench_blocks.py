"""One collocation point's derivatives: explicit against implicit rows, virtual machine against compiled C.

    python scripts/bench_blocks.py [--scene em-Ke0.2] [--modes 3] [--instances 2970] [--repeat 5] [--json FILE]

Builds the slew NLP's point block (``ocp.transcription``: one collocation point of one sample) in both row forms
(``Options.implicit``), counts the instructions of its value, Jacobian and Lagrangian-Hessian Functions
(``ocp.stagewise``), compiles the implicit one on an empty cache (timed) and times the Hessian Function mapped
over ``--instances`` points (2970: an 11-sample robust slew, K = 90, degree 3) in CasADi's virtual machine and
compiled, medians of ``--repeat``, side by side in one run. This is what ``COMPILE_MIN_INSTANCES`` weighs: the
compile against the evaluations it saves.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="em-Ke0.2")
    ap.add_argument("--modes", type=int, default=3)
    ap.add_argument("--instances", type=int, default=2970)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    os.environ["FLEXARM_CACHE"] = tempfile.mkdtemp(prefix="flexarm-bench-blocks-")
    from model.compiled import compiled_functions
    from model.dynamics import build_model
    from model.scene import load_scene
    from ocp.stagewise import block_functions
    from ocp.transcription import Options, Transcription

    model = build_model(load_scene(args.scene).with_model(modes=args.modes))
    out = {"scene": args.scene, "modes": args.modes, "instances": args.instances}
    fns = {}
    for implicit in (False, True):
        tr = Transcription((model,), Options(K=2, degree=3, scheme="legendre", compiled=False, implicit=implicit))
        point = next(b.fn for b in tr.blocks.blocks if b.fn.name() == "point")
        fns[implicit] = block_functions(point)[0]
        out["implicit" if implicit else "explicit"] = {f.name(): f.n_instructions() for f in fns[implicit]}
        print("implicit" if implicit else "explicit", out["implicit" if implicit else "explicit"], flush=True)
    t = time.perf_counter()
    compiled = compiled_functions(fns[True])
    out["compile_s"] = time.perf_counter() - t
    print(f"compile (implicit, -O1): {out['compile_s']:.1f} s", flush=True)
    lag_vm, lag_cc = fns[True][3], compiled[3]
    rng = np.random.default_rng(0)
    n = args.instances
    args_ = [rng.uniform(-1, 1, (lag_vm.size1_in(0), n)), np.abs(rng.uniform(0.5, 2, (lag_vm.size1_in(1), n))),
             rng.uniform(-1, 1, (lag_vm.size1_in(2), n)), np.ones((1, n))]
    times = {"vm": [], "compiled": []}
    maps = {"vm": lag_vm.map(n), "compiled": lag_cc.map(n)}
    for _ in range(args.repeat):
        for name, F in maps.items():
            t = time.perf_counter()
            F(*args_)
            times[name].append(time.perf_counter() - t)
    out["hessian_map_s"] = {k: float(np.median(v)) for k, v in times.items()}
    out["vm_over_compiled"] = out["hessian_map_s"]["vm"] / out["hessian_map_s"]["compiled"]
    saved = (out["hessian_map_s"]["vm"] - out["hessian_map_s"]["compiled"]) / n
    out["instance_evaluations_to_repay_compile"] = out["compile_s"] / saved
    print(f"Hessian of {n} points: VM {out['hessian_map_s']['vm']:.3f} s, compiled "
          f"{out['hessian_map_s']['compiled']:.4f} s ({out['vm_over_compiled']:.1f}x); the compile is repaid after "
          f"{out['instance_evaluations_to_repay_compile']:.0f} point-Hessian evaluations", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
