#!/usr/bin/env python3
"""Side by side: millpose's paper-mode SNFIR against pysindy's STLSQ on the same library matrix.

Usage:
    pip install numpy scipy pysindy
    cargo build --release
    OMP_NUM_THREADS=1 python3 scripts/compare_pysindy.py [--dataset DIR] [--process milling-roll] [--fraction 0.7]

Both fit the paper's library (1, x(t), x(t-1), all quadratic monomials of the 24 lagged inputs: 325 columns)
with threshold 1e-4 and 10 rounds on the first `fraction` of the rows, raw units (mm, deg, N m), and are scored
with the paper's metric on the rest. Timing: pysindy's `fit` (library matrix given, so only STLSQ is timed)
against millpose's whole training (`train_secs` in its JSON: building the normal equations from the samples
and thresholding), each the fastest of `--rounds` runs. pysindy runs on the threads numpy's BLAS is given
(OMP_NUM_THREADS=1 pins it to one); millpose once on one thread (MILLPOSE_THREADS=1) and once on every core
(its normal equations are summed over fixed row segments, so both give the same coefficients).
"""
import argparse, json, os, subprocess, sys, time

import numpy as np
import scipy.io as sio

SUFFIX = {"milling-1": "1", "milling-2": "2", "hole-milling": "3", "milling-roll": "Roll",
          "milling-yaw": "Yaw", "milling-pitch": "Pitch"}


def load(dataset, process):
    s = SUFFIX[process]
    get = lambda kind: sio.loadmat(os.path.join(dataset, f"{kind}_Milling_{s}.mat"))[f"{kind}_Milling_{s}"].astype(float)
    return get("Camera_LM"), get("Ground_Truth"), get("Torques")


def library(x):
    """Rows t = 1..n-1 of [1, x(t), x(t-1), z_i z_j for i <= j] in millpose's column order."""
    z = np.hstack([x[1:], x[:-1]])
    i, j = np.triu_indices(z.shape[1])
    return np.hstack([np.ones((len(z), 1)), z, z[:, i] * z[:, j]])


def paper_metric(pred, truth):
    e = np.abs(pred - truth)
    return np.linalg.norm(e[:, :3].mean(0)), np.linalg.norm(e[:, 3:].mean(0))


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default=os.path.join(here, "..", "..", "shared", "dataset"))
    ap.add_argument("--process", default="milling-roll")
    ap.add_argument("--fraction", type=float, default=0.7)
    ap.add_argument("--rounds", type=int, default=3, help="runs of each; the fastest counts")
    # The release binary where cargo puts it (CARGO_TARGET_DIR when set, as in CI), or $MILLPOSE.
    default = os.environ.get("MILLPOSE") or os.path.join(
        os.environ.get("CARGO_TARGET_DIR") or os.path.join(here, "..", "target"), "release", "millpose")
    ap.add_argument("--millpose", default=default)
    args = ap.parse_args()

    import pysindy
    lm, gt, tq = load(args.dataset, args.process)
    n = len(lm)
    k = int(np.floor(args.fraction * n))
    theta = library(np.hstack([lm, tq]))  # row r is time r + 1
    train, truth = theta[: k - 1], gt[1:k]
    opt = pysindy.STLSQ(threshold=1e-4, alpha=0.0, max_iter=10, normalize_columns=False, unbias=False)
    pysindy_secs = float("inf")
    for _ in range(max(1, args.rounds)):
        t0 = time.perf_counter()
        opt.fit(train, truth)
        pysindy_secs = min(pysindy_secs, time.perf_counter() - t0)
    xi = opt.coef_.T
    et_py, er_py = paper_metric(theta[k - 1:] @ xi, gt[k:])

    def millpose(threads):
        env = dict(os.environ)
        if threads:
            env["MILLPOSE_THREADS"] = str(threads)
        best = None
        for _ in range(max(1, args.rounds)):
            out = subprocess.run([args.millpose, "evaluate", "--dataset", args.dataset, "--process", args.process,
                                  "--method", "snfir-paper", "--train-fractions", str(args.fraction), "--json"],
                                 check=True, capture_output=True, text=True, env=env)
            split = json.loads(out.stdout)["processes"][0]["methods"][0]["splits"][0]
            if best is None or split["train_secs"] < best["train_secs"]:
                best = split
        return best

    threads = os.environ.get("OMP_NUM_THREADS", "all cores")
    print(f"{args.process}, training on the first {k} rows ({args.fraction:.0%}), library {theta.shape[1]} columns")
    print(f"pysindy {pysindy.__version__} STLSQ ({threads} BLAS threads): fit {pysindy_secs:8.3f} s  "
          f"nonzeros {np.count_nonzero(xi):4d}  E_T {et_py:.3f} mm  E_R {er_py:.3f} deg")
    for label, n in [("one thread", 1), ("every core", None)]:
        split = millpose(n)
        print(f"millpose snfir-paper ({label}): train {split['train_secs']:8.3f} s  "
              f"E_T {split['et_mm']:.3f} mm  E_R {split['er_deg']:.3f} deg  "
              f"speed-up {pysindy_secs / split['train_secs']:.0f}x")


if __name__ == "__main__":
    sys.exit(main())
