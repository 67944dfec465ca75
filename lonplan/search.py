"""Most likely paths of an actor from its path occupancy (DESIGN section 9).

A heuristic reading of a *spatial* prediction. LaneOccupancyNet says, per lane cell, how
likely the actor occupies it at some time within the horizon; it says neither when, nor
which branch the actor takes. This module reads that as a tree of branches and a reach per
branch. It is not a learned path or timing model; evaluate it (minADE/minFDE of the timed
paths, calibration of the branch probabilities) before trusting its numbers.

The reading:

1. The tree. Nodes are the actor's unique cells (``cell_keys``: paths share a cell up to
   the point where their lane sequences differ), edges join consecutive cells of a path
   (``networkx.DiGraph``), and a virtual source joins the roots: the first cells of the
   distinct start lanes. A start lane next to the actor's own (a lane change in progress)
   is one more root; there are no lateral edges, so the graph is a tree.
2. "Occupied within H" is read as "reached": along every path, p becomes its running
   minimum (a cell cannot be reached without the cells before it). :class:`BranchTree`
   reports how many unique cells that lowered.
3. Shares. At a fork (and among the roots), branch b gets q_b = p_b / sum of its siblings'
   p_b, where p_b is the p of b's first *clear* cell: one that overlaps its siblings' cells
   by less than 10 % of its area and lies at least the actor's half diagonal from them.
   Diverging lanes overlap near the split, and a cell is labelled occupied wherever the
   swept footprint touches it (DESIGN section 5): an actor whose center stays on a
   sibling's lane can touch any cell within its half diagonal of that lane's cells (a box's
   corners swing out in a turn), so such cells say nothing about the choice. Where no cell
   within ``_DEPTH_WINDOW`` cells of the first one under 10 % is clear (lanes that run on
   side by side), that first one is read (the lane-change roots of step 1 are such lanes).
   Overlaps are areas of shapely intersections, one vectorized call per depth window;
   clearances are STRtree ``dwithin`` queries, one per depth and only on cells under 10 %.
   Siblings whose p_b are all 0 share equally.
4. A path's probability is the product of the shares along it; the leaves' probabilities
   sum to 1. The k most probable leaves come from Dijkstra on -log q from the virtual
   source (``networkx.single_source_dijkstra``); leaves of probability 0 are left out.
5. Forks beyond the reach. A fork whose branches are all unlikely to be reached given the
   path so far (max_b p_b / Q < 0.2, the early level; Q the product of the shares entered
   before it) is no choice the prediction informs: its shares are read from p near 0,
   and the early reach of every leaf below lies before its branches' cells. The leaves
   below such a fork are one path (:func:`most_likely_paths` sums their probabilities and
   takes the geometry of the most probable), so k paths are k different readings rather
   than copies of one.
6. Reach. Given the path, the probability of reaching cell k is p_k / Q_k, where Q_k is
   the product of the shares of the branches the path has entered by cell k (a branch
   counts from its first clear cell on), capped at 1. The reach is the last cell where
   that is >= 0.5; the late and early reaches use 0.8 (nearer) and 0.2 (farther)
   (:class:`~lonplan.config.ReachLevels`; ``lonplan evaluate-trajectories`` measures how
   often the recorded position lies beyond the reach read at each level). Choice: the
   design's p_k / p_b, with p_b the p of the branch's first cell, equals this where the
   actor surely reaches the fork; where it does not (a fork near the edge of the horizon),
   dividing by p_b would condition on reaching the fork and push every reach past it.
7. The reach cell holds the front bumper: the center's target is
   ``cell_length (k + 0.5) - length / 2`` metres along the path, never behind the current
   position (0) nor past the path's end.

Shapes: P paths, K cells per path, N cells along one path (its valid ones), S stations.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import numpy.typing as npt
import shapely

from lonplan.config import REACH_LEVELS_DEFAULT, TIMING_DEFAULT, ReachLevels, TimingConfig
from lonplan.errors import ConfigError, SceneError
from lonplan.geometry import FloatArray
from lonplan.paths import LanePath, lane_starts
from lonplan.predictors.path_occupancy import ActorState, PathOccupancy
from lonplan.scene import ActorKind
from lonplan.timing import TimedTrajectory, time_along

SOURCE = -1
"""The virtual source node of every :class:`BranchTree` (cell keys are >= 0)."""
OVERLAP_SHARE = 0.1
"""A branch's cell "overlaps its siblings" when this share of its area or more does."""

IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class BranchTree:
    """The branch tree of one actor's path occupancy.

    Attributes:
        actor_id: the actor.
        graph: ``networkx.DiGraph`` over ``SOURCE`` and the unique valid cell keys. Node
            attributes: ``depth`` (cell index), ``p`` (after the running minimum),
            ``p_raw``; edge attribute ``weight`` = -log q for the first edge of a branch
            (inf where q = 0), 0 elsewhere.
        roots: first cells of the distinct start lanes.
        leaves: cells without successors.
        share: branch start (a root or a fork's child) -> its share q_b.
        branch_depth: branch start -> index of its first clear cell (step 3 of the module
            docstring: where the share is read, and from where Q_k counts it).
        running_min_changed: unique cells whose p the running minimum lowered.
        num_cells: unique valid cells.
        forks_beyond_reach: forks whose branches lie beyond the early reach (step 5 of the
            module docstring); the leaves below one are merged into one path.
    """

    actor_id: str
    graph: nx.DiGraph = field(repr=False)
    roots: tuple[int, ...]
    leaves: tuple[int, ...]
    share: dict[int, float] = field(repr=False)
    branch_depth: dict[int, int] = field(repr=False)
    running_min_changed: int
    num_cells: int
    forks_beyond_reach: frozenset[int] = frozenset()

    @property
    def running_min_changed_share(self) -> float:
        """Share of the unique cells whose p the running minimum lowered (0 if none)."""
        return self.running_min_changed / self.num_cells if self.num_cells else 0.0

    def leaf_probabilities(self) -> dict[int, float]:
        """Leaf -> product of the shares from the source (they sum to 1)."""
        dist = nx.single_source_dijkstra_path_length(self.graph, SOURCE, weight="weight")
        return {leaf: math.exp(-dist[leaf]) for leaf in self.leaves}


@dataclass(frozen=True, eq=False)
class ActorPath:
    """One of an actor's most likely paths: its probability, reach and geometry.

    Attributes:
        actor_id / t_index: the actor-frame.
        horizon_s: the prediction's horizon (the reach is where the actor is then).
        probability: product of the branch shares along the path (summed over the leaves
            merged below a fork beyond the reach).
        path_indices: indices into the prediction's ``paths`` of the candidate paths that end
            in this path's leaves (the first one, of the most probable leaf, gives the
            geometry).
        cell_keys: (N,) the path's valid cells.
        p: (N,) their probabilities after the running minimum.
        p_given_path: (N,) p / Q: the probability of reaching each cell given the path
            (capped at 1: siblings' p_b can sum to more than 1).
        running_min_changed: cells of this path whose p the running minimum lowered.
        reach_cell / reach_late_cell / reach_early_cell: last cell where ``p_given_path``
            is at least the nominal / late / early level (:class:`ReachLevels`: 0.5 / 0.8 /
            0.2 by default; 0 where none is).
        reach_s_m / reach_late_s_m / reach_early_s_m: the actor center's target arc length
            for those cells (front bumper in the cell's middle), in [0, path length].
        lane_ids: the lanes of the path; lane_start_s_m: (L,) the arc length where each
            begins (<= 0 for the first).
        centerline_m: (S,2) path centerline; stations_s_m: (S,) its arc length (0 at the
            actor's projection); station_speed_limit_mps: (S,) lane speed limits (NaN: none).
        cell_length_m: arc length of one cell; path_length_m: the path's arc length.
        state: the actor's state (None where the prediction has none; then the reach's
            front-bumper correction uses the default vehicle length, and ``timed`` fails).
    """

    actor_id: str
    t_index: int
    horizon_s: float
    probability: float
    path_indices: tuple[int, ...]
    cell_keys: IntArray = field(repr=False)
    p: FloatArray = field(repr=False)
    p_given_path: FloatArray = field(repr=False)
    running_min_changed: int
    reach_cell: int
    reach_late_cell: int
    reach_early_cell: int
    reach_s_m: float
    reach_late_s_m: float
    reach_early_s_m: float
    lane_ids: tuple[str, ...]
    lane_start_s_m: FloatArray = field(repr=False)
    centerline_m: FloatArray = field(repr=False)
    stations_s_m: FloatArray = field(repr=False)
    station_speed_limit_mps: FloatArray = field(repr=False)
    cell_length_m: float
    path_length_m: float
    state: ActorState | None = field(default=None, repr=False)

    def reach_at(self, levels: FloatArray) -> FloatArray:
        """The center's target arc length (G,) for reaches read at ``levels`` (G,) instead.

        The same reading as ``reach_s_m`` (the last cell whose ``p_given_path`` is at least
        the level, front bumper in its middle), e.g. to measure how the reach's levels are
        calibrated (``lonplan evaluate-trajectories``).
        """
        cells = _last_at_least(self.p_given_path, np.asarray(levels, dtype=np.float64))
        return _center_s(cells, self.cell_length_m, self.path_length_m, _size_m(self.state)[0])

    def timed(
        self,
        horizon_s: float | None = None,
        dt_s: float = 0.1,
        config: TimingConfig = TIMING_DEFAULT,
    ) -> TimedTrajectory:
        """Time the path with ruckig (:func:`lonplan.timing.time_along`).

        The center is at ``reach_s_m`` at the prediction's horizon; ``early`` / ``late``
        reach ``reach_early_s_m`` / ``reach_late_s_m`` then.

        Args:
            horizon_s: last sample time (None: the prediction's horizon). Another horizon
                still puts the reach at the prediction's horizon; past it the final speed
                is held.
            dt_s: sample spacing.
            config: limits by actor kind.

        Raises:
            SceneError: the path has no actor state.
        """
        if self.state is None:
            raise SceneError(
                f"actor {self.actor_id!r}: the prediction carries no ActorState, so its "
                "paths cannot be timed (PathOccupancy.state is None)"
            )
        traj = time_along(
            self.centerline_m,
            self.stations_s_m,
            self.state,
            self.reach_s_m,
            self.horizon_s if horizon_s is None else horizon_s,
            early_s_m=self.reach_early_s_m,
            late_s_m=self.reach_late_s_m,
            speed_limit_mps=self.station_speed_limit_mps,
            reach_time_s=self.horizon_s,
            probability=self.probability,
            actor_id=self.actor_id,
            dt_s=dt_s,
            config=config,
        )
        return dataclasses.replace(traj, lane_ids=self.lane_ids, lane_start_s_m=self.lane_start_s_m)


@dataclass(frozen=True)
class _Cells:
    """The actor's unique valid cells, indexed 0..U-1, and each path's row of indices."""

    keys: IntArray  # (U,) cell key of each unique cell
    depth: IntArray  # (U,)
    p: FloatArray  # (U,) after the running minimum
    p_raw: FloatArray  # (U,)
    polygons: npt.NDArray[np.object_]  # (U,)
    rows: list[IntArray]  # per path: unique indices of its valid cells, in order
    index: IntArray  # (P, K) unique index of each path's cell, -1 where invalid


def _cells(actor: PathOccupancy) -> tuple[_Cells, FloatArray]:
    valid = actor.cell_valid
    count = valid.sum(axis=1)
    prefix = np.arange(valid.shape[1])[None, :] < count[:, None]
    if not np.array_equal(valid, prefix):
        raise SceneError(f"actor {actor.actor_id!r}: cell_valid must be a prefix of each path")
    p_rm = np.minimum.accumulate(np.where(valid, actor.p, 0.0), axis=1)
    keys_flat = actor.cell_keys[valid]
    uniq, first, inverse = np.unique(keys_flat, return_index=True, return_inverse=True)
    path_of = np.repeat(np.arange(len(count)), count)
    depth_of = np.concatenate([np.arange(c) for c in count]) if len(count) else np.zeros(0, int)
    polygons = np.array(
        [
            actor.paths[i].cell_polygons[k]
            for i, k in zip(path_of[first], depth_of[first], strict=True)
        ],
        dtype=object,
    )
    rows = np.split(inverse.astype(np.int64), np.cumsum(count)[:-1])
    index = np.full(valid.shape, -1, dtype=np.int64)
    index[valid] = inverse
    cells = _Cells(
        keys=uniq.astype(np.int64),
        depth=depth_of[first].astype(np.int64),
        p=p_rm[valid][first],
        p_raw=actor.p[valid][first],
        polygons=polygons,
        rows=rows,
        index=index,
    )
    return cells, p_rm


@dataclass(frozen=True, eq=False)
class _Fork:
    """A fork's child subtrees over the actor's cells, for the overlap and clearance tests.

    Attributes:
        polygons: (U,) the actor's unique cell polygons.
        tree: ``shapely.STRtree`` over ``polygons``.
        group: (U,) the child subtree of each cell, -1 for cells outside the fork.
    """

    polygons: npt.NDArray[np.object_]
    tree: shapely.STRtree
    group: IntArray

    def pairs(
        self, mine: IntArray, predicate: str, distance: float | None = None
    ) -> tuple[IntArray, IntArray]:
        """(position in ``mine``, cell) pairs meeting ``predicate`` across the subtrees."""
        pos, other = self.tree.query(self.polygons[mine], predicate=predicate, distance=distance)
        other_group = self.group[other]
        keep = (other_group >= 0) & (other_group != self.group[mine[pos]])
        return pos[keep], other[keep]

    def overlap_shares(self, mine: IntArray) -> FloatArray:
        """Share of each ``mine`` cell's area that the cells of the other subtrees cover.

        One STRtree query and one vectorized intersection over all candidate pairs; the sum
        of a cell's pairwise overlaps bounds the union's from above and the largest one from
        below, and the exact union is computed only where the 10 % threshold lies between.
        """
        polygons = self.polygons
        areas = np.maximum(shapely.area(polygons[mine]), 1e-12)
        covered = np.zeros(len(mine))
        pos, other = self.pairs(mine, "intersects")
        if len(pos):
            inter = shapely.area(shapely.intersection(polygons[mine[pos]], polygons[other]))
            np.add.at(covered, pos, inter)
            largest = np.zeros(len(mine))
            np.maximum.at(largest, pos, inter)
            unsure = np.flatnonzero(
                (covered >= OVERLAP_SHARE * areas) & (largest < OVERLAP_SHARE * areas)
            )
            for m in unsure:  # partners that may overlap each other: the exact union
                union = shapely.union_all(polygons[other[pos == m]])
                covered[m] = shapely.area(shapely.intersection(polygons[mine[m]], union))
        return covered / areas

    def clear(self, mine: IntArray, margin_m: float) -> npt.NDArray[np.bool_]:
        """Whether each ``mine`` cell lies farther than ``margin_m`` from the other subtrees."""
        out = np.ones(len(mine), dtype=bool)
        out[self.pairs(mine, "dwithin", margin_m)[0]] = False
        return out


_DEPTH_WINDOW = 4  # cells per depth window when looking for a branch's first clear cell


def _branch_cells(
    cells: _Cells,
    tree: shapely.STRtree,
    below: list[IntArray],
    start_depth: int,
    margin_m: float,
) -> list[tuple[int, float] | None]:
    """Per child subtree: (depth, p) of its first clear cells (step 3 of the module docstring).

    Depth windows of ``_DEPTH_WINDOW`` cells are tested in turn (most branches part within
    a few cells), each for all unresolved children at once. A child whose first cells under
    10 % overlap are followed by no clear cell within a window keeps those. None: the child
    never parts.
    """
    group = np.full(len(cells.keys), -1, dtype=np.int64)
    for g, members in enumerate(below):  # a tree: the subtrees are disjoint
        group[members] = g
    fork = _Fork(cells.polygons, tree, group)
    free: list[tuple[int, float] | None] = [None] * len(below)
    found: list[tuple[int, float] | None] = [None] * len(below)
    max_depth = max(int(cells.depth[m].max()) for m in below)
    deadline = np.full(len(below), max_depth)  # a clear cell counts up to here

    def first(picked: IntArray) -> tuple[int, float] | None:
        if not len(picked):
            return None
        d = int(cells.depth[picked].min())
        return d, float(cells.p[picked[cells.depth[picked] == d]].max())

    lo = start_depth
    while True:
        todo = [g for g in range(len(below)) if found[g] is None and lo <= deadline[g]]
        if not todo:
            break
        hi = lo + _DEPTH_WINDOW
        picks = [
            below[g][(cells.depth[below[g]] >= lo) & (cells.depth[below[g]] < hi)] for g in todo
        ]
        mine = np.concatenate(picks)
        if len(mine):
            mine_group = np.repeat(np.array(todo), [len(x) for x in picks])
            # Past a child's first cell under 10 %, a clear cell needs no overlap test.
            has_free = np.array([f is not None for f in free])
            under = has_free[mine_group]
            if not under.all():
                test = np.flatnonzero(~under)
                under[test] = fork.overlap_shares(mine[test]) < OVERLAP_SHARE
            for g in todo:
                if free[g] is None:
                    free[g] = lead = first(mine[(mine_group == g) & under])
                    if lead is not None:
                        deadline[g] = lead[0] + _DEPTH_WINDOW
            # Clearance is the costly test (polygon distances): depth by depth, only on
            # cells under 10 % overlap, until each child has its first clear cell.
            depth = cells.depth[mine]
            candidate = under & (depth <= deadline[mine_group])
            for d in range(lo, hi):
                unresolved = np.array([f is None for f in found])
                at = np.flatnonzero(candidate & (depth == d) & unresolved[mine_group])
                if not len(at):
                    continue
                hits = at[fork.clear(mine[at], margin_m)]
                for g in np.unique(mine_group[hits]).tolist():
                    found[g] = (d, float(cells.p[mine[hits[mine_group[hits] == g]]].max()))
        lo = hi
    return [f if f is not None else fr for f, fr in zip(found, free, strict=True)]


def branch_tree(actor: PathOccupancy, levels: ReachLevels = REACH_LEVELS_DEFAULT) -> BranchTree:
    """The branch tree of an actor's path occupancy (steps 1-5 of the module docstring).

    ``levels.early`` decides which forks lie beyond the reach (step 5).

    Raises:
        SceneError: ``cell_valid`` is not a prefix of some path, or the cell keys do not
            form a tree (a cell with two predecessors).
    """
    return _branch_tree(actor, levels.early)[0]


def _size_m(state: ActorState | None) -> tuple[float, float]:
    """The actor's (length, width); a car's default where the prediction has no state."""
    if state is None:
        return ActorKind.VEHICLE.default_size_m
    return state.length_m, state.width_m


def _subtree(cells: _Cells, u: int) -> IntArray:
    """Unique indices of the cells at and after cell ``u`` on the paths through it."""
    d = int(cells.depth[u])
    below = cells.index[cells.index[:, d] == u, d:]
    return np.unique(below[below >= 0])


def _branch_tree(actor: PathOccupancy, early_level: float) -> tuple[BranchTree, _Cells, FloatArray]:
    cells, p_rm = _cells(actor)
    graph = nx.DiGraph()
    graph.add_node(SOURCE, depth=-1, p=1.0, p_raw=1.0)
    for u in range(len(cells.keys)):
        graph.add_node(
            int(cells.keys[u]), depth=int(cells.depth[u]), p=cells.p[u], p_raw=cells.p_raw[u]
        )
    parent: dict[int, int] = {}
    for row in cells.rows:
        chain = [SOURCE, *cells.keys[row].tolist()]
        for a, b in itertools.pairwise(chain):
            if parent.setdefault(b, a) != a:
                raise SceneError(
                    f"actor {actor.actor_id!r}: cell {b} follows both {parent[b]} and {a}"
                )
            graph.add_edge(a, b, weight=0.0)
    index_of = {int(k): u for u, k in enumerate(cells.keys)}
    margin_m = 0.5 * math.hypot(*_size_m(actor.state))  # how far past its lane an actor touches
    tree = shapely.STRtree(cells.polygons) if len(cells.polygons) else None
    share: dict[int, float] = {}
    branch_depth: dict[int, int] = {}
    branch_p: dict[int, float] = {}
    for node in list(graph.nodes):
        children = sorted(graph.successors(node))
        if not children:
            continue
        if len(children) == 1:
            if node == SOURCE:
                share[children[0]] = 1.0
                branch_depth[children[0]] = 0
            continue
        p_b = []
        below = [_subtree(cells, index_of[c]) for c in children]
        assert tree is not None
        first = _branch_cells(cells, tree, below, int(cells.depth[index_of[children[0]]]), margin_m)
        for child, hit in zip(children, first, strict=True):
            if hit is not None:
                d, pb = hit
                p_b.append(pb)
            else:  # the branch never leaves its siblings' cells: read it at its first cell
                d = int(cells.depth[index_of[child]])
                p_b.append(float(cells.p[index_of[child]]))
            branch_depth[child] = d
            branch_p[child] = p_b[-1]
        total = sum(p_b)
        for child, pb in zip(children, p_b, strict=True):
            q = pb / total if total > 0 else 1.0 / len(children)
            share[child] = q
            graph.edges[node, child]["weight"] = -math.log(q) if q > 0 else math.inf
    roots = tuple(sorted(graph.successors(SOURCE)))
    leaves = tuple(n for n in graph.nodes if n != SOURCE and graph.out_degree(n) == 0)
    changed = int((cells.p_raw - cells.p > 1e-12).sum())
    beyond = _forks_beyond_reach(graph, share, branch_p, early_level)
    result = BranchTree(
        actor_id=actor.actor_id,
        graph=graph,
        roots=roots,
        leaves=leaves,
        share=share,
        branch_depth=branch_depth,
        running_min_changed=changed,
        num_cells=len(cells.keys),
        forks_beyond_reach=beyond,
    )
    return result, cells, p_rm


def _forks_beyond_reach(
    graph: nx.DiGraph, share: dict[int, float], branch_p: dict[int, float], early_level: float
) -> frozenset[int]:
    """The first forks on each path whose branches are all unlikely to be reached.

    A fork (not the source: its roots are the actor's present lanes) is beyond the reach when
    ``max_b p_b / Q < early_level``, Q being the product of the shares entered before it.
    Below such a fork nothing is tested: the whole subtree is one path.
    """
    beyond: set[int] = set()
    stack = [(SOURCE, 1.0)]
    while stack:
        node, q = stack.pop()
        children = list(graph.successors(node))
        if len(children) > 1 and node != SOURCE:
            reached = max(branch_p[c] for c in children) / max(q, 1e-300)
            if reached < early_level:
                beyond.add(node)
                continue
        stack.extend((c, q * share.get(c, 1.0)) for c in children)
    return frozenset(beyond)


def _last_at_least(values: FloatArray, levels: FloatArray) -> IntArray:
    """Per level (G,), the last index of ``values`` (N,) at least that level (0: none)."""
    hits = values[None, :] >= np.asarray(levels, dtype=np.float64)[:, None] - 1e-12
    last = values.shape[0] - 1 - np.argmax(hits[:, ::-1], axis=1)
    return np.where(hits.any(axis=1), last, 0).astype(np.int64)


def most_likely_paths(
    actor: PathOccupancy, k: int = 3, levels: ReachLevels = REACH_LEVELS_DEFAULT
) -> list[ActorPath]:
    """The actor's ``k`` most probable paths, most probable first (a heuristic reading).

    Reads the spatial occupancy prediction (per cell: occupied at some time within the
    horizon) as branch choices and reaches, as the module docstring describes: running
    minimum along each path, branch shares at forks from the first clear cells,
    path probability = product of shares, the k best leaves by Dijkstra on -log q (the
    leaves below a fork beyond the reach merged into one path), reaches
    at ``levels`` of the probability given the path (0.5 nominal, 0.8 late and 0.2 early
    by default). It is not a temporal prediction; the timing (:meth:`ActorPath.timed`) is
    a further model.

    Args:
        actor: one actor's :class:`PathOccupancy` (``predict``'s output).
        k: how many paths at most (fewer where the tree has fewer readings of probability
            > 0).
        levels: where the reaches are read (and which forks lie beyond the reach).

    Returns:
        Up to ``k`` :class:`ActorPath`, by decreasing probability (ties: by path index);
        their probabilities sum to at most 1. Empty for an actor without valid cells.

    Raises:
        ConfigError: ``k`` < 1.
        SceneError: malformed cells (see :func:`branch_tree`).
    """
    if k < 1:
        raise ConfigError(f"k must be >= 1, got {k}")
    tree, cells, p_rm = _branch_tree(actor, levels.early)
    if not tree.leaves:
        return []
    dist, route = nx.single_source_dijkstra(tree.graph, SOURCE, weight="weight")
    length_m = _size_m(actor.state)[0]
    end_of: dict[int, list[int]] = {}
    for i, row in enumerate(cells.rows):
        if len(row):
            end_of.setdefault(int(cells.keys[row[-1]]), []).append(i)
    groups = _leaf_groups(tree, dist, route, end_of)
    out = []
    for head, leaves, probability in groups[:k]:
        leaf = leaves[0]
        indices = tuple(i for lf in leaves for i in end_of[lf])
        i = indices[0]
        path = actor.paths[i]
        keys = np.asarray(route[leaf][1:], dtype=np.int64)
        n = len(keys)
        p = p_rm[i, :n]
        q = np.ones(n)
        shared = route[head][1:]  # a merged group's shares stop at its fork
        for node in shared:
            if node in tree.share:
                q[tree.branch_depth[node] :] *= tree.share[node]
        # Siblings' p_b can sum to more than 1 (an actor touches the cells of several
        # lanes), so p / Q can exceed 1: it is a probability, capped there.
        given = np.minimum(p / np.maximum(q, 1e-300), 1.0)
        reach = _last_at_least(given, np.array([levels.nominal, levels.late, levels.early]))
        target = _center_s(reach, path.cell_length_m, path.length_m, length_m)
        out.append(
            ActorPath(
                actor_id=actor.actor_id,
                t_index=actor.t_index,
                horizon_s=actor.horizon_s,
                probability=min(1.0, probability),
                path_indices=indices,
                cell_keys=keys,
                p=p.copy(),
                p_given_path=given,
                running_min_changed=int((actor.p[i, :n] - p > 1e-12).sum()),
                reach_cell=int(reach[0]),
                reach_late_cell=int(reach[1]),
                reach_early_cell=int(reach[2]),
                reach_s_m=float(target[0]),
                reach_late_s_m=float(target[1]),
                reach_early_s_m=float(target[2]),
                lane_ids=path.lane_ids,
                lane_start_s_m=_lane_starts(path),
                centerline_m=path.centerline_m,
                stations_s_m=path.stations_s_m,
                station_speed_limit_mps=path.station_speed_limit_mps,
                cell_length_m=path.cell_length_m,
                path_length_m=path.length_m,
                state=actor.state,
            )
        )
    return out


def _lane_starts(path: LanePath) -> FloatArray:
    """(L,) arc length where each of the path's lanes begins (the first: behind the actor)."""
    starts = lane_starts(path.station_lane_index, path.stations_s_m, len(path.lane_ids))
    starts[0] = -path.start_s_m
    return starts


def _leaf_groups(
    tree: BranchTree,
    dist: dict[int, float],
    route: dict[int, list[int]],
    end_of: dict[int, list[int]],
) -> list[tuple[int, list[int], float]]:
    """The tree's readings, most probable first: (head, leaves, probability) each.

    A leaf below a fork beyond the reach belongs to that fork's group (head = the fork), any
    other leaf is its own (head = the leaf). A group's leaves are ordered most probable
    first (ties: by path index), so the first gives the geometry; its probability is the
    sum of theirs. Leaves and groups of probability 0 are left out.
    """
    members: dict[int, list[int]] = {}
    for leaf in tree.leaves:
        if not math.isfinite(dist[leaf]):
            continue
        head = next((n for n in route[leaf] if n in tree.forks_beyond_reach), leaf)
        members.setdefault(head, []).append(leaf)

    def order(leaf: int) -> tuple[float, int]:
        return dist[leaf], end_of[leaf][0]

    groups = []
    for head, leaves in members.items():
        leaves.sort(key=order)
        probability = sum(math.exp(-dist[leaf]) for leaf in leaves)
        if probability > 0:
            groups.append((head, leaves, probability))
    groups.sort(key=lambda g: (-g[2], order(g[1][0])[1]))
    return groups


def _center_s(
    cells: IntArray, cell_length_m: float, path_length_m: float, length_m: float
) -> FloatArray:
    """Center arc lengths (G,), in [0, path length]: front bumper mid-cell of ``cells`` (G,)."""
    front = cell_length_m * (cells + 0.5)
    return np.clip(front - length_m / 2.0, 0.0, path_length_m)


__all__ = ["ActorPath", "BranchTree", "branch_tree", "most_likely_paths"]
