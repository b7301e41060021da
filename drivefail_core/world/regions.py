"""Split the street network into areas, so that Dataset 3 drives streets the others never drive.

A seeded k-means of the routable nodes' positions into three regions (the best of a few seeded
starts: the one whose smallest region has the most road), each region's routes confined to the
largest strongly connected part of its own streets. Streets between two regions are driven by
no one. An extract too small to split this way falls back to one shared network, and says so.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REGIONS = 3
MIN_NODES, MIN_SPAN_M = 20, 250.0  # a region must be at least this routable, else no split
STARTS, ITERATIONS = 8, 25


@dataclass
class Partition:
    """Routable nodes per region (``nodes[r]``), their road length, and how the split went."""

    nodes: list            # per region: sorted node indices (largest strongly connected part)
    road_km: list          # per region: undirected road length between those nodes
    split: bool            # False: one network shared by every dataset (``note`` says why)
    note: str = ""


def _scc(graph, nodes) -> list:
    import networkx as nx

    sub = graph.subgraph(nodes)
    if sub.number_of_nodes() == 0:
        return []
    return sorted(max(nx.strongly_connected_components(sub), key=len))


def road_km(net, nodes) -> float:
    inside = np.zeros(len(net.node_xy), bool)
    inside[list(nodes)] = True
    keep = inside[net.edge_u] & inside[net.edge_v]
    seen, total = set(), 0.0
    for k in np.flatnonzero(keep):
        key = (min(net.edge_u[k], net.edge_v[k]), max(net.edge_u[k], net.edge_v[k]))
        if key not in seen:
            seen.add(key)
            total += float(np.linalg.norm(np.diff(net.edge_coords[k], axis=0), axis=1).sum())
    return total / 1000


def _routable(net, nodes) -> bool:
    return len(nodes) >= MIN_NODES and np.ptp(net.node_xy[nodes], axis=0).max() >= MIN_SPAN_M


def partition(net, graph, all_nodes: list, seed: int, regions: int = REGIONS) -> Partition:
    """Seeded regions of ``all_nodes`` (the routable network); falls back to one shared region."""
    xy = net.node_xy[all_nodes]
    rng = np.random.default_rng([int(seed), 0x9E61])
    best, best_score = None, -1.0
    for _ in range(STARTS):
        centre = xy[rng.choice(len(xy), regions, replace=False)]
        for _ in range(ITERATIONS):
            label = ((xy[:, None] - centre[None]) ** 2).sum(-1).argmin(axis=1)
            centre = np.stack([xy[label == r].mean(axis=0) if (label == r).any() else centre[r]
                               for r in range(regions)])
        parts = [_scc(graph, [all_nodes[i] for i in np.flatnonzero(label == r)])
                 for r in range(regions)]
        if not all(_routable(net, p) for p in parts):
            continue
        km = [road_km(net, p) for p in parts]
        if min(km) > best_score:
            best, best_score = (parts, km), min(km)
    if best is None:
        return Partition(nodes=[list(all_nodes)] * regions,
                         road_km=[road_km(net, all_nodes)] * regions, split=False,
                         note=f"the extract is too small to split into {regions} routable areas "
                              f"(each needs {MIN_NODES} nodes over {MIN_SPAN_M:.0f} m): all "
                              "datasets drive the same streets")
    return Partition(nodes=best[0], road_km=[round(k, 3) for k in best[1]], split=True)
