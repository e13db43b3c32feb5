"""The Ray driver: every job of a run's graph as a Ray task, in dependency order.

Each task runs `causarm job RUN_DIR ID` in a subprocess on whichever node Ray picks, with as many
CPUs reserved as the job's `threads`. The run directory must be the same path on every node (a
shared POSIX filesystem: NFS, Lustre, a bind mount). A job is idempotent and atomic, so a task whose
worker or node died is simply run again (Ray's `max_retries`), and a driver stopped and started
again resubmits every job: those done before return at once.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from .graph import Graph, load_graph


class JobFailed(Exception):
    """`causarm job` exited non-zero: the job's own error, not a lost worker (never retried)."""


def _die_with_parent() -> None:
    """In the child: be killed when the Ray worker that started us dies (Linux)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def run_one(binary: str, run_dir: str, job_id: str, *_waited_for: object) -> tuple[str, float]:
    """Runs one job (the Ray task's body); returns its id and wall time."""
    start = time.monotonic()
    proc = subprocess.run(
        [binary, "job", run_dir, job_id],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_die_with_parent,
    )
    if proc.returncode != 0:
        tail = proc.stderr.strip()[-4000:]
        raise JobFailed(f"job {job_id} failed (exit {proc.returncode}):\n{tail}")
    return job_id, time.monotonic() - start


def _hours(s: float) -> str:
    return f"{s / 3600:.2f} h" if s >= 360 else f"{s:.0f} s"


def submit(graph: Graph, binary: str, run_dir: Path, retries: int) -> int:
    """Submits every job, waits for all, prints progress; returns the exit status."""
    import ray

    task = ray.remote(max_retries=retries, retry_exceptions=False)(run_one)
    refs: dict[str, object] = {}
    names: dict[object, str] = {}
    for j in graph.jobs:
        ref = task.options(num_cpus=j.threads, name=j.id).remote(
            binary, str(run_dir), j.id, *(refs[a] for a in j.after)
        )
        refs[j.id] = ref
        names[ref] = j.id
    pending = list(refs.values())
    done = 0
    width = len(str(len(pending)))
    start = time.monotonic()
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        try:
            job_id, wall = ray.get(ready[0])
        except Exception as e:  # the job's error (JobFailed) or a task lost past its retries
            print(f"error: {names[ready[0]]}: {e}", file=sys.stderr)
            for ref in pending:
                ray.cancel(ref, force=True)
            return 1
        done += 1
        print(f"[{done:>{width}}/{len(refs)}] {job_id} ({wall:.1f} s)", flush=True)
    print(f"all {len(refs)} jobs done in {time.monotonic() - start:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m causarm_ray", description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path, help="a run directory written by `causarm jobs`")
    p.add_argument(
        "--address",
        default=None,
        help="the Ray cluster (`auto`: the one `ray start` made here; `ray://host:10001`); "
        "default: a local cluster in this process",
    )
    p.add_argument(
        "--causarm",
        default=os.environ.get("CAUSARM_BIN", "causarm"),
        help="the causarm binary, at the same path on every node (default: $CAUSARM_BIN or `causarm`)",
    )
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local cluster (no --address)")
    p.add_argument("--retries", type=int, default=3, help="reruns of a job whose worker or node died")
    args = p.parse_args(argv)

    run_dir = args.run_dir.resolve()
    graph = load_graph(run_dir)
    binary = shutil.which(args.causarm) or str(Path(args.causarm).resolve())
    if not os.access(binary, os.X_OK):
        raise SystemExit(f"{args.causarm} is not an executable causarm binary (pass --causarm PATH)")

    import ray

    env = {k: os.environ[k] for k in ("LD_LIBRARY_PATH", "RUST_LOG") if k in os.environ}
    ray.init(
        address=args.address,
        num_cpus=args.num_cpus if args.address is None else None,
        runtime_env={"env_vars": env},
        include_dashboard=False,
        log_to_driver=False,
    )
    cpus = int(ray.cluster_resources().get("CPU", 1))
    nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
    print(
        f"experiment {graph.experiment}: {len(graph.jobs)} jobs, {_hours(graph.total_cost_s())} of work "
        f"(estimated), critical path {_hours(graph.critical_path_s())}; on this cluster's {nodes} node(s), "
        f"{cpus} CPUs: about {_hours(graph.estimate_s(cpus))}",
        flush=True,
    )
    try:
        status = submit(graph, binary, run_dir, args.retries)
    except KeyboardInterrupt:
        print("stopped: the jobs done so far are kept; run the same command again to go on", file=sys.stderr)
        return 130
    if status == 0 and (run_dir / "report.md").exists():
        print(f"report in {run_dir / 'report.md'}")
    return status


if __name__ == "__main__":
    sys.exit(main())
