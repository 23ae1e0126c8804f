#!/usr/bin/env python3
"""allantools' `oadev` on the workload of `cargo bench --bench noise` (oadev_octave_1e7):
10^7 phase points of white FM at tau0 = 0.1 s, every octave tau. Prints the median of
--runs wall times and the taus computed. docs/noise.md quotes it beside the criterion
median of the same run on the same machine.

    python3 -m venv /tmp/allan-venv && /tmp/allan-venv/bin/pip install allantools==2024.6
    /tmp/allan-venv/bin/python benches/allantools_oadev.py --runs 3
"""
import argparse
import statistics
import time

import numpy as np
import allantools


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--points", type=int, default=10_000_000)
    a = ap.parse_args()
    rng = np.random.default_rng(1)
    rate = 2.4e-7 / np.sqrt(0.1) * rng.standard_normal(a.points)
    phase = np.concatenate(([0.0], np.cumsum(rate) * 0.1))
    times = []
    for _ in range(a.runs):
        t0 = time.perf_counter()
        taus, dev, _, _ = allantools.oadev(phase, rate=10.0, data_type="phase", taus="octave")
        times.append(time.perf_counter() - t0)
    print(f"allantools {allantools.__version__ if hasattr(allantools, '__version__') else ''} "
          f"oadev, {a.points} points, {len(taus)} octave taus: median {statistics.median(times):.3f} s "
          f"over {a.runs} runs ({', '.join(f'{t:.3f}' for t in times)})")


if __name__ == "__main__":
    main()
