"""Index plumbing that batches per-part networks of equal shape (SPEC §4 speed requirement).

``PartIndex`` takes the part id of every item (query or sample) and the groups of parts that share
one network shape. For each group it precomputes a padded (G, n_max) index of the group's items
and the inverse permutation that puts the concatenated valid outputs back in item order, so a
forward pass is: gather per group → one ``GroupedMLP`` (bmm) per group → one gather back.
"""
from __future__ import annotations

from typing import Sequence

import torch


class PartIndex:
    def __init__(self, item_part: torch.Tensor, groups: Sequence[Sequence[int]]):
        item_part = torch.as_tensor(item_part, dtype=torch.long)
        self.n_items = int(item_part.numel())
        self.groups = [list(g) for g in groups]
        self.index: list[torch.Tensor] = []       # per group (G, n_max) item positions (padded with 0)
        self.valid_flat: list[torch.Tensor] = []  # per group positions of valid entries in G*n_max
        self.counts: list[list[int]] = []
        order = []
        for g in self.groups:
            pos = [torch.nonzero(item_part == p, as_tuple=True)[0] for p in g]
            n_max = max(1, max(int(x.numel()) for x in pos))
            idx = torch.zeros(len(g), n_max, dtype=torch.long)
            flat = []
            for i, x in enumerate(pos):
                idx[i, : x.numel()] = x
                flat.append(i * n_max + torch.arange(x.numel()))
                order.append(x)
            self.index.append(idx)
            self.valid_flat.append(torch.cat(flat) if flat else torch.zeros(0, dtype=torch.long))
            self.counts.append([int(x.numel()) for x in pos])
        perm = torch.cat(order) if order else torch.zeros(0, dtype=torch.long)
        if perm.numel() != self.n_items or (self.n_items and torch.unique(perm).numel() != self.n_items):
            raise ValueError("PartIndex: every item must belong to exactly one listed part")
        self.inverse = torch.argsort(perm)

        self._on: dict = {}

    def _dev(self, device) -> tuple:
        """(index, valid_flat, inverse) on ``device`` (copied once per device)."""
        key = str(device)
        if key not in self._on:
            self._on[key] = ([i.to(device) for i in self.index], [v.to(device) for v in self.valid_flat],
                             self.inverse.to(device))
        return self._on[key]

    def gather(self, g: int, x: torch.Tensor, dim: int) -> torch.Tensor:
        """Items of group g from x along ``dim`` → the item axis becomes (G, n_max) at ``dim``."""
        idx = self._dev(x.device)[0][g]
        out = x.index_select(dim, idx.reshape(-1))
        return out.reshape(*x.shape[:dim], *idx.shape, *x.shape[dim + 1:])

    def scatter(self, outputs: Sequence[torch.Tensor]) -> torch.Tensor:
        """outputs[g]: (B, G*n_max, C) per group (item-major within part) → (B, n_items, C)."""
        _, valid_flat, inverse = self._dev(outputs[0].device)
        valid = [o.index_select(1, v) for o, v in zip(outputs, valid_flat)]
        cat = torch.cat(valid, dim=1)
        return cat.index_select(1, inverse)
