"""Runs a causarm experiment's job graph on a Ray cluster.

`causarm jobs experiment-N --out DIR` writes the graph (`jobs.json` in the run directory);
`python -m causarm_ray RUN_DIR --address ADDRESS` submits every job as a Ray task, in dependency
order, each running `causarm job RUN_DIR ID` on a node that sees the run directory (a shared POSIX
filesystem). `python -m causarm_ray.compare A B` checks that two run directories hold the same
bytes, timings aside.
"""

from .graph import Graph, Job, load_graph

__all__ = ["Graph", "Job", "load_graph"]
