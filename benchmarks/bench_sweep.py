"""Cases per second of the smoke sweep (examples/sweeps/smoke.toml, 12 cases) on a dask LocalCluster of 1 and of
2 workers, and their ratio; the serial run in this process is the baseline measured in the same run.

Each run writes a fresh SQLite database (the timing includes what a sweep does: the shared model built and
scattered, every case evaluated and committed). The clusters listen on 127.0.0.1 with the dashboard off; they are
started, and their workers have imported cemsim, before the timed region. The benchmark passes when every run
finished every case with the serial run's results (rtol 1e-9): the rates and the ratio are measurements on a shared
machine, printed, not asserted (on two idle cores the 2-worker ratio should approach 2, less the shared setup).

Run: python benchmarks/bench_sweep.py [--json]
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

SMOKE = Path(__file__).resolve().parent.parent / "examples" / "sweeps" / "smoke.toml"


def _results(db):
    con = sqlite3.connect(str(db))
    try:
        return {r[0]: json.loads(r[1]) for r in con.execute("SELECT case_id, results FROM cases")}
    finally:
        con.close()


def _same(a, b, rtol=1e-9):
    if set(a) != set(b):
        return False
    for cid, ra in a.items():
        rb = b[cid]
        for k, v in ra.items():
            w = rb.get(k)
            if (v is None) != (w is None) or (v is not None and abs(v - w) > rtol * max(abs(v), abs(w), 1e-300)):
                return False
    return True


def _warm():
    """Import what a case needs (exudyn, python-control) in a worker before the timed region."""
    import cemsim.control.h2  # noqa: F401
    import cemsim.structure.exudyn_system  # noqa: F401
    import cemsim.sweep  # noqa: F401

    return True


def run():
    import distributed

    from cemsim.sweep import load_sweep_spec, run_sweep

    spec = load_sweep_spec(SMOKE)
    out = {"benchmark": "sweep", "spec": str(SMOKE.name)}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t, c = time.perf_counter(), time.process_time()
        serial = run_sweep(spec, tmp / "serial.sqlite", progress=False)
        out["serial"] = {"cases": serial.run, "wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c,
                         "cases_per_s": serial.cases_per_s}
        reference = _results(tmp / "serial.sqlite")
        same = len(reference) == serial.total
        for n in (1, 2):
            with distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                          dashboard_address=None) as cluster, distributed.Client(cluster) as client:
                client.wait_for_workers(n)
                client.run(_warm)
                db = tmp / f"workers{n}.sqlite"
                r = run_sweep(spec, db, client=client, progress=False)
                con = sqlite3.connect(str(db))
                cpu = sum(x[0] for x in con.execute("SELECT cpu_s FROM cases"))
                con.close()
                out[f"workers_{n}"] = {"cases": r.run, "wall_s": r.wall_s, "cases_per_s": r.cases_per_s,
                                       "worker_cpu_s_per_case": cpu / r.run}
                same = same and r.run == serial.total and _same(reference, _results(db))
    out["ratio_2_to_1_workers"] = out["workers_2"]["cases_per_s"] / out["workers_1"]["cases_per_s"]
    out["ratio_1_worker_to_serial"] = out["workers_1"]["cases_per_s"] / out["serial"]["cases_per_s"]
    out["same_results"] = same
    out["passed"] = bool(same)
    out["summary"] = (f"smoke sweep ({serial.total} cases): serial {out['serial']['cases_per_s']:.2f}, 1 worker "
                      f"{out['workers_1']['cases_per_s']:.2f}, 2 workers {out['workers_2']['cases_per_s']:.2f} "
                      "cases/s; "
                      f"2 / 1 workers x{out['ratio_2_to_1_workers']:.2f}; "
                      f"results {'equal' if same else 'DIFFER'}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from cemsim.control.evaluate import single_thread_blas

    with single_thread_blas():
        result = run()
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{'run':<12} {'cases':>5} {'wall s':>8} {'cases/s':>8} {'worker CPU s/case':>18}")
        for key in ("serial", "workers_1", "workers_2"):
            r = result[key]
            cpu = r.get("worker_cpu_s_per_case", r.get("cpu_s", 0) / max(r["cases"], 1))
            print(f"{key:<12} {r['cases']:>5} {r['wall_s']:>8.1f} {r['cases_per_s']:>8.3f} {cpu:>18.2f}")
        print(result["summary"])
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
