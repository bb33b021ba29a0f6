"""The task graph: solves as nodes, what starts them as edges.

A :class:`Node` is one job with a folder under the output folder: a solve (a task and the start
it takes), or a fan-in that picks from the solves before it (the best of a multi-start batch,
the lower of a solve and its restart, the summary of a study).  Its edges:

* ``needs``: the nodes whose results the job reads (in memory: a parent's result is handed
  to the job, never read back from the disk); a node whose parent failed is skipped, unless the
  edge is ``soft`` (a fan-in over a batch takes what converged);
* ``after``: nodes that must end before it starts (a pipeline's stage order, a chained study);
* ``early``: the node is started from the *settled iterate* of another node's solve while that
  solve goes on (docs/pipelines.md, ``early``).

Random multi-starts, distinct coarse starts, continuation stages (:mod:`ocpkit.engine.stages`),
study cases and restarts are fan-out and fan-in nodes of the same graph;
:mod:`ocpkit.engine.scheduler` runs any graph, :mod:`ocpkit.engine.build` makes one from a task,
a pipeline or a study.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterator

#: Where a node runs: ``here`` in the scheduler's process (a solve alone in its stage; Ctrl-C
#: and an early start work there as in a plain solve), ``pool`` on the executor (forked
#: processes, or Dask workers), one per CPU at a time.
PLACES = ("here", "pool")


@dataclass
class Outcome:
    """What a job returns: its result (in memory), what to checkpoint and what to log.

    Attributes
    ----------
    result : Result or None
        The node's result; None for a fan-in that found nothing (e.g. no converged start).
    ok : bool
        Whether dependents may start from it (a converged solve, a batch with a converged start).
    row : dict
        The node's line in the run's log (``pipeline.json``, ``multistart.json`` rows).
    writes : dict
        ``{folder relative to the output folder: Result}`` to save (the node's own result under
        its name, coarse stages, restarts).
    files : dict
        ``{path relative to the output folder: bytes}`` to write atomically (summaries).
    lines : list of str
        What to tell the user when the node ends (after the writes).
    """

    result: Any = None
    ok: bool = False
    row: dict = field(default_factory=dict)
    writes: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    lines: list = field(default_factory=list)

    @property
    def interrupted(self) -> bool:
        """Whether the node's solve was stopped by Ctrl-C or SIGTERM."""
        return bool(getattr(self.result, "interrupted", False))


@dataclass
class Early:
    """An ``early`` edge: start the node from ``parent``'s settled iterate (docs/pipelines.md)."""

    parent: str
    window: int = 50
    settle: float = 5e-3
    feasible: float = 1e-3


@dataclass
class Node:
    """One job of the graph (module notes).

    Attributes
    ----------
    name : str
        Unique; by default also its folder under the output folder (``folder``).
    job : callable ``job(inputs, ctx) -> Outcome``
        Plain data and code that pickles (it may run in a forked process or on a Dask worker);
        ``inputs`` maps each of ``needs`` to that node's :class:`Outcome` (soft edges: also a
        failed one, or None when skipped).
    needs, after : tuple of str
        Data and order edges.
    soft : bool
        Start also when a node of ``needs`` failed (a fan-in over a batch).
    place : str
        One of :data:`PLACES`.
    early : Early or None
    batch : str
        The fan-out the node belongs to (its progress bar), e.g. ``"standing: 50 starts"``.
    background : bool
        Started only on a CPU no waiting node wants, cancelled on Ctrl-C (report parts).
    retries : int
        Times the job is submitted again when its worker process dies; a node with retries
        (a study case) also keeps an error of its own job to itself: its outcome says it, and
        the run goes on.
    done : Outcome or None
        Set when the node's checkpoint already holds its outcome (``--resume``): not run.
    note : str
        Said when the node starts (e.g. ``"a and b at once …"`` for a stage).
    quiet_skip : bool
        Skipped without a line when a node it needs failed.
    pin : str
        The stage chain the node belongs to (:mod:`ocpkit.engine.stages`): the nodes of one pin
        run one after another in one process (the one its task's solve runs in, ``place``),
        passing what they built in memory.
    """

    name: str
    job: Any
    needs: tuple = ()
    after: tuple = ()
    soft: bool = False
    place: str = "pool"
    early: Early | None = None
    batch: str = ""
    background: bool = False
    retries: int = 0
    done: Outcome | None = None
    note: str = ""  # said when the node starts (a stage's first line)
    folder: str = ""  # its folder under the output folder, when not its name (a restart's: its task's)
    quiet_skip: bool = False  # skipped without a line (a restart after a failure)
    pin: str = ""  # its stage chain: run in one process with the other nodes of this pin


class Graph:
    """Nodes in insertion order (the order a scheduler starts ready nodes in)."""

    def __init__(self, label: str = "", nodes=(), store: Any = None) -> None:
        self.label = label
        self.store = store  # where its nodes' folders are (the Store its builder read)
        self.nodes: dict[str, Node] = {}
        for n in nodes:
            self.add(n)

    def add(self, node: Node) -> Node:
        if node.name in self.nodes:
            raise ValueError(f"graph {self.label!r}: node {node.name!r} added twice")
        for dep in (*node.needs, *node.after, *([node.early.parent] if node.early else [])):
            if dep not in self.nodes:
                raise ValueError(f"graph {self.label!r}: node {node.name!r} depends on unknown {dep!r}")
        if node.place not in PLACES:
            raise ValueError(f"node {node.name!r}: place must be one of {PLACES}; got {node.place!r}")
        self.nodes[node.name] = node
        return node

    def __iter__(self) -> Iterator[Node]:
        return iter(self.nodes.values())

    def __getitem__(self, name: str) -> Node:
        return self.nodes[name]

    def __contains__(self, name: object) -> bool:
        return name in self.nodes

    def __len__(self) -> int:
        return len(self.nodes)

    def children(self, name: str) -> list[Node]:
        """The nodes that read ``name``'s result."""
        return [n for n in self if name in n.needs]

    def early_child(self, name: str) -> Node | None:
        """The node started early from ``name``'s solve, if any."""
        return next((n for n in self if n.early is not None and n.early.parent == name), None)
