"""The Ray driver on a local Ray cluster: experiment 2's smoke preset through Ray gives the bytes
of the local run (timings aside), also when a worker is killed in the middle of a job and when
the driver is stopped and started again. `cargo xtask test-ray` runs these with the causarm
binary in $CAUSARM_BIN."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import unittest
from pathlib import Path

from causarm_ray.compare import compare
from causarm_ray.graph import load_graph

BIN = os.environ.get("CAUSARM_BIN", "")
RUN = ("experiment-2", "--preset", "smoke")


def causarm(*args: str) -> str:
    out = subprocess.run([BIN, *args], check=True, stdout=subprocess.PIPE, text=True)
    return out.stdout


def graph_dir(out: Path) -> Path:
    """Writes the smoke run's graph under `out`; returns the run directory."""
    return Path(causarm("jobs", *RUN, "--out", str(out)).strip().splitlines()[-1])


def driver(run_dir: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "causarm_ray", str(run_dir), "--causarm", BIN, "--num-cpus", "2"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def running_jobs(run_dir: Path) -> list[tuple[int, str]]:
    """The (pid, job id) of each `causarm job RUN_DIR ID` running now."""
    out = subprocess.run(["ps", "-eo", "pid=,args="], stdout=subprocess.PIPE, text=True).stdout
    jobs = []
    for line in out.splitlines():
        pid, _, args = line.strip().partition(" ")
        parts = args.split()
        if len(parts) == 4 and parts[1] == "job" and parts[2] == str(run_dir):
            jobs.append((int(pid), parts[3]))
    return jobs


def parent(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def wait_for(what, timeout: float = 300.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        found = what()
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError("timed out")


@unittest.skipUnless(BIN and os.access(BIN, os.X_OK), "set CAUSARM_BIN to a causarm binary")
class RayDriver(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = Path(tempfile.mkdtemp(prefix="causarm-ray-"))
        causarm(*RUN, "--out", str(cls.tmp / "local"))
        cls.local = cls.tmp / "local" / "experiment-2" / "smoke-seed0"

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_a_run_through_ray_has_the_bytes_of_the_local_run(self):
        run_dir = graph_dir(self.tmp / "ray")
        p = driver(run_dir)
        log, _ = p.communicate(timeout=900)
        self.assertEqual(p.returncode, 0, log)
        self.assertIn("critical path", log)
        self.assertEqual(compare(self.local, run_dir), [])

    def test_a_killed_worker_and_a_restarted_driver_end_in_the_same_bytes(self):
        run_dir = graph_dir(self.tmp / "killed")
        graph = load_graph(run_dir)
        p = driver(run_dir)
        # A worker killed while it trains a fold's FM: Ray runs the job again.
        pid, job = wait_for(lambda: next(((q, j) for q, j in running_jobs(run_dir) if j.startswith("fm/fold")), None))
        os.kill(parent(pid), signal.SIGKILL)
        # Then the driver itself stopped while an IM trains, and started again.
        wait_for(lambda: any(j.startswith("im/") for _, j in running_jobs(run_dir)))
        p.send_signal(signal.SIGINT)
        log, _ = p.communicate(timeout=120)
        self.assertNotEqual(p.returncode, 0, "the driver was stopped before the end")
        self.assertFalse((run_dir / "report.md").exists(), log)
        wait_for(lambda: not running_jobs(run_dir), timeout=120)
        p = driver(run_dir)
        log, _ = p.communicate(timeout=900)
        self.assertEqual(p.returncode, 0, log)
        self.assertIn(f"/{len(graph.jobs)}]", log)
        self.assertEqual(compare(self.local, run_dir), [], f"{job} was killed")


if __name__ == "__main__":
    unittest.main()
