"""The AOG encoding of the paper (§IV-C, Fig. 4), as numpy arrays.

Nodes numbered in pre-order; an adjacency matrix with 1 for an and-connection (and-node to
child), 2 for an or-connection, 0 otherwise; per node a one-hot type (and, or, leaf) and, for
leaves, a one-hot primitive action and a one-hot object (zeros for and-/or-nodes). Padded to
the domain's largest graph; pruned nodes are zeroed (their rows, columns and features);
flattened and concatenated.
"""

from __future__ import annotations

import numpy as np

from ml.domain.aog import AND, AOG, LEAF, NODE_TYPES, OR
from ml.domain.vocabulary import Vocabulary


class AOGEncoder:
    def __init__(self, max_nodes: int, vocabulary: Vocabulary) -> None:
        self.max_nodes = max_nodes
        self.action_index = {a: i for i, a in enumerate(vocabulary.action_tokens)}
        self.object_index = {o: i for i, o in enumerate(vocabulary.object_tokens)}
        self.node_dim = len(NODE_TYPES) + len(self.action_index) + len(self.object_index)
        self.dim = max_nodes * max_nodes + max_nodes * self.node_dim
        self._full: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _unpruned(self, aog: AOG) -> tuple[np.ndarray, np.ndarray]:
        """(adjacency, node features) of the whole graph, computed once per AOG."""
        key = id(aog)
        if key not in self._full:
            n = len(aog)
            if n > self.max_nodes:
                raise ValueError(
                    f"task {aog.task!r} has {n} nodes; this encoder pads to {self.max_nodes}"
                )
            adjacency = np.zeros((self.max_nodes, self.max_nodes), dtype=np.float32)
            features = np.zeros((self.max_nodes, self.node_dim), dtype=np.float32)
            n_types = len(NODE_TYPES)
            for node in aog.nodes:
                features[node.index, NODE_TYPES.index(node.type)] = 1.0
                if node.type == LEAF:
                    features[node.index, n_types + self.action_index[node.atomic.action]] = 1.0
                    offset = n_types + len(self.action_index)
                    features[node.index, offset + self.object_index[node.atomic.object]] = 1.0
                for child in node.children:
                    adjacency[node.index, child] = 1.0 if node.type == AND else 2.0
                assert node.type in (AND, OR, LEAF)
            # Keep the AOG alive with its cache entry so the id() key cannot be reused.
            self._full[key] = (adjacency, features, aog)  # type: ignore[assignment]
        adjacency, features, _ = self._full[key]  # type: ignore[misc]
        return adjacency, features

    def encode(self, aog: AOG, kept_mask: np.ndarray | None = None) -> np.ndarray:
        """The flattened encoding `(dim,)`; `kept_mask` (n_nodes,) marks unpruned nodes."""
        adjacency, features = self._unpruned(aog)
        if kept_mask is None:
            return np.concatenate([adjacency.ravel(), features.ravel()])
        kept = np.zeros(self.max_nodes, dtype=np.float32)
        kept[: len(aog)] = kept_mask
        adjacency = adjacency * kept[:, None] * kept[None, :]
        features = features * kept[:, None]
        return np.concatenate([adjacency.ravel(), features.ravel()])
