"""Execution order of a co-simulation from its direct-feedthrough graph."""

from __future__ import annotations

from collections.abc import Iterable, Mapping


class AlgebraicLoopError(ValueError):
    """The feedthrough graph has a cycle: no order computes every output from known inputs."""


def feedthrough_order(
    components: Iterable[str],
    connections: Iterable[tuple[str, str, str, str]],
    feedthrough: Mapping[str, Mapping[str, Iterable[str]]],
) -> list[str]:
    """Topological order (Kahn, ties broken by the given component order).

    feedthrough[comp][output] lists the inputs that output depends on directly. An edge
    src -> dst exists when a connection feeds an input of dst on which one of dst's
    outputs depends; only such edges constrain the order within a communication point.
    """
    names = list(components)
    needs: dict[str, set[str]] = {n: set() for n in names}
    for src, _, dst, dst_var in connections:
        if any(dst_var in deps for deps in feedthrough[dst].values()) and src != dst:
            needs[dst].add(src)
        elif src == dst and any(dst_var in deps for deps in feedthrough[dst].values()):
            raise AlgebraicLoopError(f"algebraic loop: {src} feeds itself through {dst_var}")
    order: list[str] = []
    while len(order) < len(names):
        ready = [n for n in names if n not in order and needs[n] <= set(order)]
        if not ready:
            stuck = [n for n in names if n not in order]
            raise AlgebraicLoopError("algebraic loop through direct feedthrough among: "
                                     + ", ".join(stuck))
        order.append(ready[0])
    return order
