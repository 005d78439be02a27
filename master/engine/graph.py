"""Graphs of a system: strongly connected components, the unit dependency order, cycles.

Unit level: :func:`dependency_order` (the Gauss-Seidel order).  Variable level: the engine's
direct-feedthrough graph uses :func:`tarjan` and :func:`find_cycle` to name algebraic loops.
"""
from __future__ import annotations

import heapq
from typing import Any, Dict, Iterable, List, Sequence, Tuple


def tarjan(nodes: Sequence, succ: Dict[Any, List]) -> List[List]:
    """Strongly connected components (iterative Tarjan), in reverse topological order."""
    index: Dict[Any, int] = {}
    low: Dict[Any, int] = {}
    on: set = set()
    stack: List = []
    out: List[List] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ.get(root, ())))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(succ.get(w, ()))))
                    advanced = True
                    break
                elif w in on:
                    low[v] = min(low[v], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                out.append(comp)
    return out


def dependency_order(names: Sequence[str], edges: Iterable[Tuple[str, str]]) -> List[str]:
    """Topological order of ``names`` under ``edges`` (a -> b: a before b), ties and cycles by declaration order.

    Each strongly connected component is ordered recursively after cutting
    the edges into its first-declared unit.
    """
    rank = {n: i for i, n in enumerate(names)}
    es = {(a, b) for a, b in edges if a != b and a in rank and b in rank}

    def order(nodes: List[str], es: set) -> List[str]:
        nodes = sorted(nodes, key=rank.get)
        succ: Dict[str, List[str]] = {n: [] for n in nodes}
        for a, b in sorted(es, key=lambda e: (rank[e[0]], rank[e[1]])):
            succ[a].append(b)
        comps = tarjan(nodes, succ)
        comp_of = {n: i for i, c in enumerate(comps) for n in c}
        indeg = {i: 0 for i in range(len(comps))}
        csucc: Dict[int, set] = {i: set() for i in range(len(comps))}
        for a, b in es:
            ca, cb = comp_of[a], comp_of[b]
            if ca != cb and cb not in csucc[ca]:
                csucc[ca].add(cb)
                indeg[cb] += 1
        key = {i: min(rank[n] for n in c) for i, c in enumerate(comps)}
        ready = sorted((i for i in indeg if indeg[i] == 0), key=key.get)
        result: List[str] = []
        while ready:
            i = ready.pop(0)
            comp = comps[i]
            if len(comp) == 1:
                result.append(comp[0])
            else:
                first = min(comp, key=rank.get)
                members = set(comp)
                inner = {(a, b) for a, b in es if a in members and b in members and b != first}
                result.extend(order(list(comp), inner))
            for j in csucc[i]:
                indeg[j] -= 1
                if indeg[j] == 0:
                    ready.append(j)
            ready.sort(key=key.get)
        return result

    return order(list(names), es)


def find_cycle(comp: List, succ: Dict[Any, List], start) -> List:
    """A cycle through ``start`` inside ``comp`` (list of nodes, start first, not repeated)."""
    members = set(comp)
    parent = {start: None}
    stack = [start]
    while stack:
        v = stack.pop()
        for w in succ.get(v, ()):
            if w not in members:
                continue
            if w == start:
                path = [v]
                while parent[path[-1]] is not None:
                    path.append(parent[path[-1]])
                return list(reversed(path))
            if w not in parent:
                parent[w] = v
                stack.append(w)
    return [start]




def topological_order(nodes: Sequence, succ: Dict[Any, List]) -> List:
    """Kahn's order of an acyclic graph; ties broken by the position in ``nodes``."""
    indeg = {n: 0 for n in nodes}
    for a in nodes:
        for b in succ[a]:
            indeg[b] += 1
    rank = {n: i for i, n in enumerate(nodes)}
    heap = [(rank[n], n) for n in nodes if indeg[n] == 0]
    heapq.heapify(heap)
    out = []
    while heap:
        _, n = heapq.heappop(heap)
        out.append(n)
        for b in succ[n]:
            indeg[b] -= 1
            if indeg[b] == 0:
                heapq.heappush(heap, (rank[b], b))
    return out
