#!/usr/bin/env python3
"""Expected values for tests/noise_deviations.rs, computed once by allantools.

Run from the repository root (allantools 2024.6, numpy, scipy in any venv):
    python3 -m venv /tmp/allan-venv && /tmp/allan-venv/bin/pip install allantools==2024.6
    /tmp/allan-venv/bin/python tests/data/allantools/make_reference.py > tests/data/allantools/reference.json

For each file: every deviation allantools has that padstream computes, at the octave
averaging factors; and, per factor, the lag-1 autocorrelation noise identification
(`autocorr_noise_id` on the phase, dmax 2 and 3), the Greenhall EDF of each estimator, and
the 1-sigma confidence interval allantools derives from them. Where allantools refuses
(fewer than 30 decimated points for the noise identification) the entry is null.
"""
import io
import json
import sys
import contextlib

import numpy as np
import allantools as at
from allantools import ci

TESTDATA = "../shared/testdata"


def numbers(path, column=None):
    rows = []
    with open(path) as f:
        for line in f:
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            parts = s.replace(",", " ").split()
            try:
                vals = [float(p) for p in parts]
            except ValueError:
                continue  # the column line
            rows.append(vals[0 if column is None else column])
    return np.array(rows)


FILES = [
    # id, path, kind, tau0, column (None: single column), mtotdev max m
    ("phase_dat", f"{TESTDATA}/allan/PHASE.DAT", "phase", 1.0, None, 333),
    ("pink_frequency", f"{TESTDATA}/allan/pink_frequency.txt", "freq", 42.0, None, 256),
    ("vqf_gyro_x", f"{TESTDATA}/real_gyro/vqf_static_gyro.csv", "freq", 0.0035, 1, 766),
]

DEVS = {
    "adev": at.adev, "oadev": at.oadev, "mdev": at.mdev, "tdev": at.tdev,
    "hdev": at.hdev, "ohdev": at.ohdev, "totdev": at.totdev,
    "mtotdev": at.mtotdev, "ttotdev": at.ttotdev,
}
GREENHALL = {  # d, overlapping, modified
    "adev": (2, False, False), "oadev": (2, True, False), "mdev": (2, True, True),
    "tdev": (2, True, True), "hdev": (3, False, False), "ohdev": (3, True, False),
}


def quiet(f, *a, **k):
    with contextlib.redirect_stdout(io.StringIO()):
        return f(*a, **k)


def main():
    out = {"allantools": at.__version__ if hasattr(at, "__version__") else "2024.6",
           "conventions": "phase x (angle) from frequency y (rate) by allantools.frequency2phase; "
                          "m = tau/tau0; noise_id on the phase (data_type='phase'); "
                          "edf_totdev and edf_mtotdev take T/tau = (N-1)/m with N phase points",
           "files": []}
    for fid, path, kind, tau0, column, mt_max in FILES:
        data = numbers(path, column)
        rate = 1.0 / tau0
        x = data if kind == "phase" else at.frequency2phase(data, rate)
        n = len(x)
        entry = {"id": fid, "path": path, "kind": kind, "tau0": tau0,
                 "column": column, "phase_points": n, "deviations": {}, "noise_id": []}
        octave = [2 ** k for k in range(0, 40) if 2 ** k < n]
        for name, f in DEVS.items():
            ms = [m for m in octave if not (name in ("mtotdev", "ttotdev") and m > mt_max)]
            taus = np.array(ms, dtype=float) * tau0
            t, dev, _, ns = quiet(f, x, rate=rate, data_type="phase", taus=taus)
            entry["deviations"][name] = [
                {"m": int(round(tt / tau0)), "value": float(d), "n": int(k)}
                for tt, d, k in zip(t, dev, ns)]
        for m in octave:
            row = {"m": m}
            for dmax in (2, 3):
                try:
                    a_int, a, d, rho = quiet(ci.autocorr_noise_id, x, m, data_type="phase",
                                             dmin=0, dmax=dmax)
                    row[f"dmax{dmax}"] = {"alpha": int(a_int), "alpha_estimate": float(a),
                                          "d": int(d), "rho": float(rho)}
                except (NotImplementedError, ValueError, np.linalg.LinAlgError):
                    row[f"dmax{dmax}"] = None
            row["edf"] = {}
            row["ci"] = {}
            for name, (d, ovl, mod) in GREENHALL.items():
                key = "dmax3" if d == 3 else "dmax2"
                if row[key] is None:
                    continue
                alpha = row[key]["alpha"]
                if alpha + 2 * d <= 1:
                    continue
                try:
                    e = quiet(ci.edf_greenhall, alpha=alpha, d=d, m=m, N=n,
                              overlapping=ovl, modified=mod)
                except NotImplementedError:
                    continue
                row["edf"][name] = float(e)
                dev = next((p["value"] for p in entry["deviations"][name] if p["m"] == m), None)
                if dev is not None and e > 0:
                    lo, hi = ci.confidence_interval(dev, e)
                    row["ci"][name] = [float(lo), float(hi)]
            if row["dmax2"] is not None:
                alpha = row["dmax2"]["alpha"]
                if alpha in (0, -1, -2):
                    row["edf"]["totdev"] = float(quiet(ci.edf_totdev, n - 1, m, alpha))
                if alpha in (2, 1, 0, -1, -2) and m <= mt_max:
                    row["edf"]["mtotdev"] = float(quiet(ci.edf_mtotdev, n - 1, m, alpha))
            entry["noise_id"].append(row)
        out["files"].append(entry)
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
