"""The job graph as `causarm jobs` writes it (`jobs.json`), and the estimates made from it."""

from __future__ import annotations

import heapq
import json
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Job:
    """One job: `causarm job RUN_DIR <id>` runs it."""

    id: str
    stage: str
    reads: tuple[str, ...]
    writes: tuple[str, ...]
    after: tuple[str, ...]
    threads: int
    cost_s: float


@dataclass(frozen=True)
class Graph:
    """A run's jobs, each listed after the jobs it waits for."""

    experiment: int
    jobs: tuple[Job, ...]

    def critical_path_s(self) -> float:
        """The longest chain of waiting jobs (estimated seconds)."""
        finish: dict[str, float] = {}
        for j in self.jobs:
            finish[j.id] = max((finish[a] for a in j.after), default=0.0) + j.cost_s
        return max(finish.values(), default=0.0)

    def total_cost_s(self) -> float:
        """Every job's estimated cost, summed (core-seconds)."""
        return sum(j.cost_s for j in self.jobs)

    def estimate_s(self, cores: int) -> float:
        """Estimated wall time on `cores` cores in all: each job, in order, on the core free
        first once the jobs it waits for are done (the same rule as `causarm jobs`)."""
        free = [0.0] * max(cores, 1)
        heapq.heapify(free)
        finish: dict[str, float] = {}
        for j in self.jobs:
            ready = max((finish[a] for a in j.after), default=0.0)
            at = heapq.heappop(free)
            end = max(ready, at) + j.cost_s
            heapq.heappush(free, end)
            finish[j.id] = end
        return max(finish.values(), default=0.0)


def load_graph(run_dir: Path) -> Graph:
    """Reads and checks `run_dir/jobs.json`: unique ids, every job after the jobs it waits for."""
    path = Path(run_dir) / "jobs.json"
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise SystemExit(f"{path} is missing: `causarm jobs experiment-N --out DIR` writes it") from None
    except json.JSONDecodeError as e:
        raise SystemExit(f"{path} is not a job graph: {e}") from None
    jobs = tuple(
        Job(
            id=j["id"],
            stage=j["stage"],
            reads=tuple(j["reads"]),
            writes=tuple(j["writes"]),
            after=tuple(j["after"]),
            threads=int(j["threads"]),
            cost_s=float(j["cost_s"]),
        )
        for j in raw["jobs"]
    )
    seen: set[str] = set()
    for j in jobs:
        missing = [a for a in j.after if a not in seen]
        if missing:
            raise SystemExit(f"{path}: job {j.id} waits for {missing[0]}, which is not listed before it")
        if j.id in seen:
            raise SystemExit(f"{path}: job id {j.id} appears twice")
        seen.add(j.id)
    return Graph(experiment=int(raw["experiment"]), jobs=jobs)
