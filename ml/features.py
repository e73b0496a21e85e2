"""Batched feature encoding shared by the models: scenes, tasks, and the parse states of AOGs.

Three things, each computed once and reused:

- `SceneEncoder.encode(scenes) -> SceneTensors`: the paper's image features f^I, plus an
  object-centric view of the same scene (one row per object token: present, attribute
  one-hots, bbox, centre) and the distances between object centres and the agent's initial
  position. Rows are cached per scene, so a scene seen in several tasks is encoded once.
- `task_one_hot(indices, n_tasks)`: the paper's f^T.
- `ParseStates`: the (task, choice prefix) states of the domain's AOGs, numbered lazily. A
  state knows the or-node to decide next, its branches (subtree node, leaves, first leaf),
  the paper's AOG encoding of the graph pruned so far, and where the plan so far has been
  (per primitive action, the object of the most recent leaf with that action). Transitions
  `(state, branch) -> state` are cached, so generation steps every sample together with
  tensor gathers only. `GraphTables` holds the static per-task structure (leaves, the leaves
  that precede each leaf in the graph, and the node levels for bottom-up aggregation).

Everything here is generic: it reads the vocabulary, the scene, the AOG structure and the
plan prefix, never a domain's rules.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import torch

from ml.domain.aog import AND, AOG, LEAF, OR
from ml.domain.domain import Domain
from ml.domain.encoding import AOGEncoder
from ml.domain.scene import Scene, image_feature_dim, image_features
from ml.domain.vocabulary import Vocabulary

# -- scenes ---------------------------------------------------------------------------------


@dataclass
class SceneTensors:
    """A batch of encoded scenes. `n` = number of object tokens; index `n` is the agent."""

    image: torch.Tensor  # (B, dim_I) the paper's f^I
    objects: torch.Tensor  # (B, n, object_dim) present, attribute one-hots, bbox, centre
    present: torch.Tensor  # (B, n) bool
    positions: torch.Tensor  # (B, n + 1, 2) object centres, then the agent's initial position
    distances: torch.Tensor  # (B, n + 1, n + 1) between centres; 0 where an object is absent

    def __len__(self) -> int:
        return self.image.shape[0]

    def index(self, idx: torch.Tensor | slice) -> SceneTensors:
        return SceneTensors(*(getattr(self, f.name)[idx] for f in fields(self)))

    def to(self, device: torch.device | str) -> SceneTensors:
        return SceneTensors(*(getattr(self, f.name).to(device) for f in fields(self)))


def object_row_dim(vocabulary: Vocabulary) -> int:
    """present (1) + one one-hot group per attribute key + bbox (4) + centre (2)."""
    return 1 + sum(len(values) for _, values in vocabulary.feature_groups) + 4 + 2


class SceneEncoder:
    """Encodes scenes into `SceneTensors`, caching each scene's rows (scenes are immutable)."""

    def __init__(self, vocabulary: Vocabulary, cache_size: int = 200_000) -> None:
        self.vocabulary = vocabulary
        self.object_index = {o: i for i, o in enumerate(vocabulary.object_tokens)}
        self.n_objects = len(vocabulary.object_tokens)
        self.object_dim = object_row_dim(vocabulary)
        self.image_dim = image_feature_dim(vocabulary)
        self.cache_size = cache_size
        self._cache: dict[Scene, tuple[np.ndarray, ...]] = {}

    def _rows(self, scene: Scene) -> tuple[np.ndarray, ...]:
        hit = self._cache.get(scene)
        if hit is not None:
            return hit
        objects = np.zeros((self.n_objects, self.object_dim), dtype=np.float32)
        positions = np.zeros((self.n_objects + 1, 2), dtype=np.float32)
        for obj in scene.objects:
            # One object per class in a scene (spec §2), so the object token is its slot.
            i = self.object_index[obj.cls]
            row = objects[i]
            row[0] = 1.0
            offset = 1
            for key, values in self.vocabulary.feature_groups:
                if key in obj.attributes:
                    row[offset + values.index(obj.attributes[key])] = 1.0
                offset += len(values)
            row[offset : offset + 4] = obj.bbox
            row[offset + 4 : offset + 6] = obj.center
            positions[i] = obj.center
        positions[-1] = scene.agent
        present = np.zeros(self.n_objects + 1, dtype=bool)
        present[:-1] = objects[:, 0] > 0
        present[-1] = True
        diff = positions[:, None, :] - positions[None, :, :]
        distances = np.sqrt((diff**2).sum(-1)).astype(np.float32)
        distances *= present[:, None] & present[None, :]
        rows = (image_features(scene, self.vocabulary), objects, present[:-1], positions, distances)
        if len(self._cache) >= self.cache_size:
            self._cache.clear()  # a crude bound; hits within one pass are what matter
        self._cache[scene] = rows
        return rows

    def encode(self, scenes: Sequence[Scene]) -> SceneTensors:
        rows = [self._rows(s) for s in scenes]
        if not rows:
            n = self.n_objects
            return SceneTensors(
                torch.zeros(0, self.image_dim),
                torch.zeros(0, n, self.object_dim),
                torch.zeros(0, n, dtype=torch.bool),
                torch.zeros(0, n + 1, 2),
                torch.zeros(0, n + 1, n + 1),
            )
        stacked = [np.stack(parts) for parts in zip(*rows, strict=True)]
        return SceneTensors(*(torch.from_numpy(a) for a in stacked))


def task_one_hot(indices: torch.Tensor, n_tasks: int) -> torch.Tensor:
    """The paper's f^T from 1-based task numbers: (B,) -> (B, n_tasks)."""
    return torch.nn.functional.one_hot(indices - 1, n_tasks).float()


# -- the static structure of every task's AOG ------------------------------------------------


class GraphTables:
    """Per task (a row, in the domain's task order): leaves, node levels, leaf context.

    Leaves are numbered per task in pre-order (position `l`); `leaf_node[row, l]` is the node.
    `levels` lists, deepest first, the non-leaf nodes of each height with their children
    (padded with the `TRUE`/`FALSE` scratch columns `n_nodes`/`n_nodes + 1`), so that a
    bottom-up aggregation over every task's graph is a handful of gathers.
    """

    def __init__(self, domain: Domain) -> None:
        vocab = domain.vocabulary
        self.domain = domain
        self.task_names = domain.task_names
        self.task_row = {name: r for r, name in enumerate(self.task_names)}
        self.action_index = {a: i for i, a in enumerate(vocab.action_tokens)}
        self.object_index = {o: i for i, o in enumerate(vocab.object_tokens)}
        self.n_actions = len(vocab.action_tokens)
        self.n_objects = len(vocab.object_tokens)
        aogs = [domain.task(n).aog for n in self.task_names]
        self.n_rows = len(aogs)
        self.n_nodes = max(len(a) for a in aogs)
        self.max_leaves = max(max(len(a.leaves()) for a in aogs), 1)
        self.max_branches = max(
            (a.n_branches(o) for a in aogs for o in a.or_node_indices), default=2
        )
        self.task_number = torch.tensor([domain.task(n).index for n in self.task_names])

        shape = (self.n_rows, self.max_leaves)
        self.leaf_action = np.full(shape, self.n_actions, dtype=np.int64)  # pad = n_actions
        self.leaf_object = np.full(shape, self.n_objects, dtype=np.int64)
        self.leaf_node = np.zeros(shape, dtype=np.int64)
        self.leaf_mask = np.zeros(shape, dtype=bool)
        # What the plan surely does before a leaf (see _plan_predecessors), as atomic actions
        # (action * n_objects + object) and as the objects they involve.
        self.leaf_preceding = np.zeros(
            (self.n_rows, self.max_leaves, self.n_actions * self.n_objects), dtype=np.float32
        )
        self.leaf_context = np.zeros((self.n_rows, self.max_leaves, self.n_objects), np.float32)
        self.leaf_position: list[dict[int, int]] = []  # per row: node -> leaf position
        for r, aog in enumerate(aogs):
            positions: dict[int, int] = {}
            for node in aog.nodes:
                if node.type != LEAF:
                    continue
                l = len(positions)  # noqa: E741
                positions[node.index] = l
                a = self.action_index[node.atomic.action]
                o = self.object_index[node.atomic.object]
                self.leaf_action[r, l], self.leaf_object[r, l] = a, o
                self.leaf_node[r, l] = node.index
                self.leaf_mask[r, l] = True
            for node_index, l in positions.items():  # noqa: E741
                for step in _plan_predecessors(aog, node_index):
                    a, o = self.action_index[step.action], self.object_index[step.object]
                    self.leaf_preceding[r, l, a * self.n_objects + o] = 1.0
                    self.leaf_context[r, l, o] = 1.0
            self.leaf_position.append(positions)

        # Heights: a leaf is 0, an inner node 1 + its tallest child (an empty and-node is 1).
        heights = []
        for aog in aogs:
            h = [0] * len(aog)
            for node in reversed(aog.nodes):
                if node.type != LEAF:
                    h[node.index] = 1 + max((h[c] for c in node.children), default=0)
            heights.append(h)
        self.levels: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        true_col, false_col = self.n_nodes, self.n_nodes + 1
        max_height = max(max(h) for h in heights)
        for height in range(1, max_height + 1):
            per_row = [
                [n for n in aog.nodes if heights[r][n.index] == height]
                for r, aog in enumerate(aogs)
            ]
            width = max(len(p) for p in per_row)
            n_children = max((len(n.children) for p in per_row for n in p), default=1) or 1
            nodes = np.full((self.n_rows, width), true_col, dtype=np.int64)
            # Padding nodes write into the TRUE column and must leave it true: and-nodes
            # over TRUE children stay true.
            children = np.full((self.n_rows, width, n_children), true_col, dtype=np.int64)
            is_or = np.zeros((self.n_rows, width), dtype=bool)
            for r, p in enumerate(per_row):
                for j, node in enumerate(p):
                    nodes[r, j] = node.index
                    is_or[r, j] = node.type == OR
                    pad = false_col if node.type == OR else true_col
                    kids = list(node.children) + [pad] * (n_children - len(node.children))
                    children[r, j] = kids
                    assert node.type in (AND, OR)
            self.levels.append((nodes, children, is_or))

    def tensors(self) -> dict[str, torch.Tensor]:
        """The static tables as tensors (what the models register as buffers)."""
        out = {
            "leaf_action": torch.from_numpy(self.leaf_action),
            "leaf_object": torch.from_numpy(self.leaf_object),
            "leaf_node": torch.from_numpy(self.leaf_node),
            "leaf_mask": torch.from_numpy(self.leaf_mask),
            "leaf_preceding": torch.from_numpy(self.leaf_preceding),
            "leaf_context": torch.from_numpy(self.leaf_context),
            "task_number": self.task_number,
        }
        for h, (nodes, children, is_or) in enumerate(self.levels):
            out[f"level{h}_nodes"] = torch.from_numpy(nodes)
            out[f"level{h}_children"] = torch.from_numpy(children)
            out[f"level{h}_is_or"] = torch.from_numpy(is_or)
        return out


def _plan_predecessors(aog: AOG, index: int) -> list:
    """The atomic actions that surely come before node `index` in any plan reaching it: the
    leaves under the earlier children of each and-node on the path from the root, except
    those under a choice between alternatives (an or-node with two non-empty branches: which
    one is taken is not known here). Optional steps (an or-node of one step or nothing)
    count: whether or not the step is taken, the plan involves its object."""
    parent = {c: n.index for n in aog.nodes for c in n.children}
    out = []
    child = index
    while child in parent:
        up = aog.nodes[parent[child]]
        if up.type == AND:
            for sibling in up.children[: up.children.index(child)]:
                out.extend(_certain_leaves(aog, sibling))
        child = up.index
    return out


def _certain_leaves(aog: AOG, index: int) -> list:
    node = aog.nodes[index]
    if node.type == LEAF:
        return [node.atomic]
    if node.type == OR:
        non_empty = [c for c in node.children if aog.leaves_under(c)]
        if len(non_empty) > 1:
            return []
        return [a for c in non_empty for a in _certain_leaves(aog, c)]
    return [a for c in node.children for a in _certain_leaves(aog, c)]


def _log1mexp(x: torch.Tensor) -> torch.Tensor:
    """log(1 - exp(x)) for x <= 0, stable at both ends."""
    x = x.clamp(max=-1e-7)
    return torch.where(x > -0.6931, torch.log(-torch.expm1(x)), torch.log1p(-torch.exp(x)))


def aggregate_feasibility(
    tables: GraphTables,
    buffers: dict[str, torch.Tensor],
    rows: torch.Tensor,
    leaf_logit: torch.Tensor,
    floor: float = -30.0,
) -> torch.Tensor:
    """Soft logic over each sample's AOG: how likely each node's subtree can be carried out.

    A leaf holds with probability sigmoid(leaf_logit); an and-node needs all its children
    (product), an or-node any one (noisy-or). This is the AOG's own semantics, nothing about
    the domain. rows: (B,) task rows; leaf_logit: (B, max_leaves). Returns the log-odds per
    node, (B, n_nodes + 2) (the last two are the TRUE/FALSE scratch columns).
    """
    batch = rows.shape[0]
    n_cols = tables.n_nodes + 2
    log_p = leaf_logit.new_zeros(batch, n_cols)
    log_q = leaf_logit.new_full((batch, n_cols), floor)  # log(1 - p)
    log_p[:, -1], log_q[:, -1] = floor, 0.0  # the FALSE column
    leaf_nodes = buffers["leaf_node"][rows]  # (B, L)
    mask = buffers["leaf_mask"][rows]
    # Padding leaves point at node 0, which the aggregation overwrites later: the root is
    # never a leaf of a real graph.
    lp = torch.nn.functional.logsigmoid(leaf_logit).clamp(min=floor)
    lq = torch.nn.functional.logsigmoid(-leaf_logit).clamp(min=floor)
    log_p = log_p.scatter(1, leaf_nodes, torch.where(mask, lp, log_p.gather(1, leaf_nodes)))
    log_q = log_q.scatter(1, leaf_nodes, torch.where(mask, lq, log_q.gather(1, leaf_nodes)))
    for h in range(len(tables.levels)):
        nodes = buffers[f"level{h}_nodes"][rows]  # (B, M)
        children = buffers[f"level{h}_children"][rows]  # (B, M, C)
        is_or = buffers[f"level{h}_is_or"][rows]
        flat = children.reshape(batch, -1)
        child_p = log_p.gather(1, flat).view_as(children)
        child_q = log_q.gather(1, flat).view_as(children)
        and_p = child_p.sum(-1).clamp(min=floor)
        or_q = child_q.sum(-1).clamp(min=floor)
        new_p = torch.where(is_or, _log1mexp(or_q).clamp(min=floor), and_p)
        new_q = torch.where(is_or, or_q, _log1mexp(and_p).clamp(min=floor))
        log_p = log_p.scatter(1, nodes, new_p)
        log_q = log_q.scatter(1, nodes, new_q)
    return log_p - log_q


# -- parse states ---------------------------------------------------------------------------

COMPLETE = -1  # the transition target when a choice completes the parse
INVALID = -2  # a branch the or-node does not have


class ParseStates:
    """The (task, choice prefix) states met so far, numbered, with their features as tensors.

    Numbering is lazy: `state(task_row, prefix)` adds a state on first sight, and
    `advance(states, choices)` follows `(state, branch)` transitions, adding the few distinct
    targets a step reaches. Tensors are rebuilt only when states were added.
    """

    def __init__(self, tables: GraphTables, aog_encoder: AOGEncoder | None = None) -> None:
        self.tables = tables
        self.domain = tables.domain
        self.encoder = aog_encoder or AOGEncoder(self.domain.max_nodes, self.domain.vocabulary)
        self._aogs = [self.domain.task(n).aog for n in tables.task_names]
        self._ids: dict[tuple[int, tuple[int, ...]], int] = {}
        self._keys: list[tuple[int, tuple[int, ...]]] = []
        self._rows: list[dict[str, np.ndarray | int]] = []
        self._next: dict[tuple[int, int], int] = {}
        self._tensors: dict[str, torch.Tensor] | None = None
        self._transitions: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self._keys)

    def key(self, state: int) -> tuple[int, tuple[int, ...]]:
        return self._keys[state]

    def state(self, task_row: int, prefix: Sequence[int]) -> int:
        """The id of (task, prefix); the prefix must leave an or-node to decide."""
        key = (int(task_row), tuple(int(c) for c in prefix))
        found = self._ids.get(key)
        if found is not None:
            return found
        aog = self._aogs[key[0]]
        walk = aog.walk(key[1])
        if walk.complete:
            raise ValueError(f"the choices {list(key[1])} complete the parse of {aog.task!r}")
        self._rows.append(self._describe(key[0], aog, key[1], walk))
        self._ids[key] = len(self._keys)
        self._keys.append(key)
        self._tensors = None
        return self._ids[key]

    def _describe(self, row: int, aog: AOG, prefix: tuple[int, ...], walk) -> dict:
        t = self.tables
        or_node = walk.next_or_node
        children = aog.nodes[or_node].children
        n_b = t.max_branches
        branch_node = np.full(n_b, t.n_nodes + 1, dtype=np.int64)  # pad: the FALSE column
        branch_leaves = np.zeros((n_b, t.max_leaves), dtype=np.float32)
        first_leaf = np.full(n_b, t.max_leaves, dtype=np.int64)  # pad: no leaf
        first_object = np.full(n_b, t.n_objects, dtype=np.int64)  # pad: the agent column
        first_action = np.full(n_b, t.n_actions, dtype=np.int64)  # pad: "no action"
        # What kind of branch: 0 = a single leaf, 1 = empty (ε), 2 = a subtree whose
        # alternatives are all subtrees, 3 = a subtree beside a leaf or an empty branch (e.g.
        # "the plan, or fail"), 4 = padding.
        branch_kind = np.full(n_b, 4, dtype=np.int64)
        positions = t.leaf_position[row]
        for b, child in enumerate(children):
            branch_node[b] = child
            leaves = [positions[i] for i in range(child, aog.subtree_end[child]) if i in positions]
            branch_leaves[b, leaves] = 1.0
            if leaves:
                first_leaf[b] = leaves[0]
                first_object[b] = t.leaf_object[row, leaves[0]]
                first_action[b] = t.leaf_action[row, leaves[0]]
            node_type = aog.nodes[child].type
            branch_kind[b] = 0 if node_type == LEAF else (1 if not leaves else 2)
        subtrees = branch_kind[: len(children)] == 2
        if subtrees.any() and not subtrees.all():
            branch_kind[: len(children)][subtrees] = 3
        # Where the plan so far has been: per primitive action, the object of its most recent
        # leaf; the agent's initial position (column n_objects) where it has not occurred.
        last_object = np.full(t.n_actions, t.n_objects, dtype=np.int64)
        has_action = np.zeros(t.n_actions, dtype=np.float32)
        last_action, last_obj = t.n_actions, t.n_objects  # "nothing yet" tokens
        for step in walk.plan:
            a, o = t.action_index[step.action], t.object_index[step.object]
            last_object[a], has_action[a] = o, 1.0
            last_action, last_obj = a, o
        return {
            "task_row": row,
            "or_node": or_node,
            "n_branches": len(children),
            "depth": len(prefix),
            "plan_length": len(walk.plan),
            "branch_node": branch_node,
            "branch_leaves": branch_leaves,
            "first_leaf": first_leaf,
            "first_object": first_object,
            "first_action": first_action,
            "branch_kind": branch_kind,
            "last_object": last_object,
            "has_action": has_action,
            "last_action": last_action,
            "last_leaf_object": last_obj,
            "aog": self.encoder.encode(aog, aog.kept_mask(prefix)),
        }

    def sequence(self, task_row: int, choices: Sequence[int]) -> list[int]:
        """The states a complete choice list passes through, one per or-node decision."""
        return [self.state(task_row, choices[:k]) for k in range(len(choices))]

    def tensors(self) -> dict[str, torch.Tensor]:
        if self._tensors is None:
            keys = self._rows[0].keys() if self._rows else ()
            rows = self._rows
            self._tensors = {k: torch.from_numpy(np.stack([r[k] for r in rows])) for k in keys}
        return self._tensors

    def expand_all(self, max_states: int = 200_000) -> None:
        """Number every reachable state of every task (breadth-first), so that decoding never
        meets a new one. A domain past `max_states` is refused with a message."""
        frontier = [self.state(row, ()) for row in range(self.tables.n_rows)]
        while frontier:
            nxt = []
            for s in frontier:
                row, prefix = self._keys[s]
                for b in range(int(self._rows[s]["n_branches"])):
                    if (s, b) in self._next:
                        continue
                    new_prefix = (*prefix, b)
                    if self._aogs[row].walk(new_prefix).complete:
                        self._next[(s, b)] = COMPLETE
                        continue
                    known = len(self._keys)
                    target = self.state(row, new_prefix)
                    self._next[(s, b)] = target
                    if target >= known:
                        nxt.append(target)
                if len(self._keys) > max_states:
                    raise ValueError(
                        f"the domain's AOGs have more than {max_states} parse states; "
                        "split the larger graphs into tasks"
                    )
            frontier = nxt
        self._transitions = None

    def transitions(self) -> torch.Tensor:
        """(n_states, max_branches): the next state, COMPLETE, or INVALID (no such branch).

        Call after `expand_all`; a transition not yet numbered reads as INVALID."""
        if self._transitions is None or self._transitions.shape[0] != len(self):
            table = torch.full((len(self), self.tables.max_branches), INVALID, dtype=torch.long)
            for (s, b), target in self._next.items():
                table[s, b] = target
            self._transitions = table
        return self._transitions

    def advance(self, states: torch.Tensor, choices: torch.Tensor) -> torch.Tensor:
        """Next states for (B,) states and their chosen branches; COMPLETE where done."""
        pairs = states * self.tables.max_branches + choices
        out = torch.empty_like(states)
        unique, inverse = torch.unique(pairs, return_inverse=True)
        targets = []
        for p in unique.tolist():
            s, b = divmod(p, self.tables.max_branches)
            nxt = self._next.get((s, b))
            if nxt is None:
                row, prefix = self._keys[s]
                new_prefix = (*prefix, b)
                if self._aogs[row].walk(new_prefix).complete:
                    nxt = COMPLETE
                else:
                    nxt = self.state(row, new_prefix)
                self._next[(s, b)] = nxt
                self._transitions = None
            targets.append(nxt)
        out = torch.tensor(targets, dtype=states.dtype)[inverse]
        return out


def branch_distances(
    scenes: SceneTensors, first_object: torch.Tensor, last_object: torch.Tensor
) -> torch.Tensor:
    """Distance from each branch's first-leaf object to where the plan so far has been.

    first_object: (B, n_b) object tokens (n = the agent column); last_object: (B, n_a)
    per primitive action the object of its most recent leaf (or the agent column).
    Returns (B, n_b, n_a + 1): one distance per action slot, then to the agent's start.
    """
    batch, n_b = first_object.shape
    n_cols = scenes.distances.shape[-1]
    agent = torch.full((batch, 1), n_cols - 1, dtype=last_object.dtype)
    targets = torch.cat([last_object, agent], dim=1)  # (B, n_a + 1)
    rows = scenes.distances.gather(1, first_object.unsqueeze(-1).expand(batch, n_b, n_cols))
    return rows.gather(2, targets.unsqueeze(1).expand(batch, n_b, targets.shape[1]))
