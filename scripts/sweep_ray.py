#!/usr/bin/env python3
"""Run a millpose sweep as Ray tasks: the same plan, jobs and table as `millpose sweep run`.

    python scripts/sweep_ray.py SWEEP.toml [--address auto] [--out DIR] [--cpus-per-job 2]
                                [--retries 2] [--millpose PATH] [--json]

The driver plans the sweep with `millpose sweep plan` and writes DIR/plan.jsonl (a DIR holding another
plan is refused; jobs already done there are skipped, so a rerun resumes). Each job is one Ray task that
runs `millpose sweep run-one` on the node it lands on, into a scratch folder there, and returns the job's
record (`job.json`), report (`report.json`) and the end of its log; the driver writes them into DIR/<id>/,
so the nodes need no shared file system. A task whose process dies without a record (killed, out of memory,
node lost) is retried up to --retries times; a job that fails by itself (its error is in its record) is
not, since it would fail again. At the end the driver runs `millpose sweep collect DIR`: the table, summary
and plots are the same as the local runner's for the same plan (only `run_time_s` differs). Only the
records, reports and logs come back: the jobs' .mat streams and plots stay in the nodes' scratch folders,
which are removed. Exit status: `sweep collect`'s (0 when every job ran, 2 when some failed).

Each node needs the millpose binary (--millpose, default: `millpose` on PATH, else this checkout's
target/release/millpose) and the sweep's scenario files at the paths the plan names (a container image
built from the repository, or the same checkout on every node). See docs/sweeps.md for a cluster.

Without --address, Ray starts a local instance (all of this machine's cores; --num-cpus to limit it).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PLAN_FILE = "plan.jsonl"
JOB_FILE = "job.json"
REPORT_FILE = "report.json"


def find_millpose(given):
    if given:
        return str(Path(given).resolve())
    on_path = shutil.which("millpose")
    if on_path:
        return on_path
    here = Path(__file__).resolve().parent.parent
    target = Path(os.environ.get("CARGO_TARGET_DIR", here / "target"))
    built = target / "release" / "millpose"
    if built.is_file():
        return str(built)
    sys.exit("error: no millpose binary: pass --millpose PATH, put it on PATH, or build it (cargo build --release)")


def plan(millpose, sweep):
    done = subprocess.run([millpose, "sweep", "plan", str(sweep)], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(done.stderr.strip() or f"error: millpose sweep plan exited with {done.returncode}")
    return done.stdout


def jobs_of(plan_text):
    return [json.loads(line) for line in plan_text.splitlines() if line.strip()]


def keep_plan(out, plan_text):
    path = out / PLAN_FILE
    if path.exists():
        if jobs_of(path.read_text()) != jobs_of(plan_text):
            sys.exit(f"error: {path} holds another plan: use another --out, or delete the folder to start again")
        return
    partial = out / (PLAN_FILE + ".partial")
    partial.write_text(plan_text)
    partial.replace(path)


def finished(out, job):
    folder = out / job["id"]
    try:
        record = json.loads((folder / JOB_FILE).read_text())
    except (OSError, ValueError):
        return False
    return record.get("status") == "ok" and record.get("job") == job and (folder / REPORT_FILE).is_file()


def write_atomic(path, text):
    partial = path.with_name(path.name + ".partial")
    partial.write_text(text)
    partial.replace(path)


class JobCrashed(Exception):
    """The job's process ended without a record: worth another try."""


def die_with_parent():
    """In the job's process: end it when the Ray worker that started it dies (Linux), so that a task Ray
    kills or retries leaves no job running on."""
    try:
        import ctypes
        import signal
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def failed_record(job, error):
    return {"format": "millpose-sweep-job/1", "job": job, "status": "failed", "error": error, "run_time_s": 0.0}


def run_job(millpose, plan_text, index, threads):
    """One job on whichever node Ray chose; returns its files' text. Raises JobCrashed (which Ray retries)
    only when the job's process ended without a record; any other failure is the job's failed record."""
    job = jobs_of(plan_text)[index]
    started = time.monotonic()
    try:
        with tempfile.TemporaryDirectory(prefix="millpose-job-") as scratch:
            scratch = Path(scratch)
            (scratch / PLAN_FILE).write_text(plan_text)
            out = scratch / "out"
            command = [millpose, "sweep", "run-one", str(scratch / PLAN_FILE), "--index", str(index),
                       "--out", str(out), "--render-threads", str(threads)]
            # Mesa's CPU rasteriser would start a thread per core of the node in every job.
            env = dict(os.environ)
            env.setdefault("LP_NUM_THREADS", str(threads))
            done = subprocess.run(command, stdin=subprocess.DEVNULL, capture_output=True, text=True, env=env,
                                  preexec_fn=die_with_parent)
            folder = out / job["id"]
            if not (folder / JOB_FILE).is_file():
                log = "\n".join(done.stderr.splitlines()[-5:])
                raise JobCrashed(f"{job['id']}: millpose exited with {done.returncode} without a record after "
                                 f"{time.monotonic() - started:.1f} s; the end of its log:\n{log}")
            report = folder / REPORT_FILE
            return {
                "record": (folder / JOB_FILE).read_text(),
                "report": report.read_text() if report.is_file() else None,
                "log": done.stderr,
            }
    except JobCrashed:
        raise
    except Exception as error:  # no binary on this node, no scratch space, ...: the job's own failure
        record = failed_record(job, f"on {os.uname().nodename}: {type(error).__name__}: {error}")
        record["run_time_s"] = time.monotonic() - started
        return {"record": json.dumps(record, indent=2), "report": None, "log": ""}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=__doc__.split("\n\n", 2)[2])
    parser.add_argument("sweep", type=Path, help="the sweep file (SWEEP.toml)")
    parser.add_argument("--address", help="a Ray cluster's address (`auto`: the cluster this node belongs to); "
                                          "default: a new local instance")
    parser.add_argument("--num-cpus", type=int, help="cores of the local instance (without --address)")
    parser.add_argument("--out", type=Path, help="output folder (default: sweeps/<sweep name>)")
    parser.add_argument("--cpus-per-job", type=float, default=1.0,
                        help="cores Ray reserves for each job (default 1); also its render threads")
    parser.add_argument("--retries", type=int, default=2, help="tries after a crashed job's first (default 2)")
    parser.add_argument("--millpose", help="the millpose binary (the same path on every node)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON (as `sweep collect --json`)")
    args = parser.parse_args()

    try:
        import ray
    except ImportError:
        sys.exit("error: Ray is not installed: pip install 'ray==2.61.0' (or run the jobs with `millpose sweep run`)")

    millpose = find_millpose(args.millpose)
    plan_text = plan(millpose, args.sweep)
    jobs = jobs_of(plan_text)
    out = args.out or Path("sweeps") / jobs[0]["sweep"]
    out.mkdir(parents=True, exist_ok=True)
    keep_plan(out, plan_text)
    todo = [job for job in jobs if not finished(out, job)]
    if len(todo) < len(jobs):
        print(f"{len(jobs) - len(todo)} of {len(jobs)} jobs are done already in {out}: running the other {len(todo)}",
              file=sys.stderr)

    init = {"address": args.address} if args.address else {"num_cpus": args.num_cpus}
    ray.init(**init, include_dashboard=False, log_to_driver=False)
    threads = max(1, min(16, int(args.cpus_per_job)))
    task = ray.remote(num_cpus=args.cpus_per_job, max_retries=args.retries,
                      retry_exceptions=True)(run_job)
    plan_ref = ray.put(plan_text)
    pending = {task.remote(millpose, plan_ref, job["index"], threads): job for job in todo}
    count, failed, started = 0, 0, time.monotonic()
    while pending:
        # Whatever is ready within a second, at least one: a long plan is not rescanned per job.
        ready, _ = ray.wait(list(pending), num_returns=1)
        more, _ = ray.wait(list(pending), num_returns=len(pending), timeout=1.0)
        for ref in dict.fromkeys(ready + more):
            job = pending.pop(ref)
            folder = out / job["id"]
            folder.mkdir(parents=True, exist_ok=True)
            try:
                files = ray.get(ref)
            except Exception as error:  # the task's last try failed: the job is recorded as failed
                files = {"record": json.dumps(failed_record(
                    job, f"the Ray task failed after {args.retries + 1} tries: {error}"), indent=2),
                    "report": None, "log": ""}
            if files["report"] is not None:
                write_atomic(folder / REPORT_FILE, files["report"])
            (folder / "log.txt").write_text(files["log"])
            write_atomic(folder / JOB_FILE, files["record"])
            record = json.loads(files["record"])
            count += 1
            failed += record["status"] != "ok"
            note = f", {failed} failed" if failed else ""
            print(f"{job['id']} {record['status']} in {record['run_time_s']:.1f} s ({count}/{len(todo)}{note}, "
                  f"{time.monotonic() - started:.0f} s)", file=sys.stderr)
            if record["status"] != "ok":
                print(f"  {record.get('error', '')}", file=sys.stderr)
    ray.shutdown()

    collect = [millpose, "sweep", "collect", str(out)] + (["--json"] if args.json else [])
    sys.exit(subprocess.run(collect).returncode)


if __name__ == "__main__":
    main()
