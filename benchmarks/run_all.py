"""Run every benchmark and print its figures (``make bench``). Tests never time anything;
this is where speed and accuracy figures are measured."""

from __future__ import annotations

import importlib.util
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
ORDER = ["bench_forward", "bench_modal", "bench_inversion", "bench_pipeline",
         "bench_calibration", "bench_chains"]


def _load(name):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv=None) -> int:
    import logging

    # Quality warnings (e.g. half-power on short records) are part of what is measured;
    # one line per trial would bury the figures.
    logging.getLogger("estimator").setLevel(logging.ERROR)
    names = (argv if argv else sys.argv[1:]) or [n for n in ORDER if (HERE / f"{n}.py").exists()]
    results, failed = {}, []
    for name in names:
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            results[name] = _load(name).main()
        except Exception as exc:  # report and go on: one broken benchmark hides no other
            print(f"{name} FAILED: {exc!r}")
            failed.append(name)
        print(f"--- {name}: {time.perf_counter() - t0:.1f} s", flush=True)
    out = HERE / "results.json"
    out.write_text(json.dumps(results, indent=2, default=str))
    print(f"\nall figures saved to {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
