"""The master's algorithm before it steps: connections, which outputs follow which inputs
directly (``Dependencies``), the stepping and initialisation orders, and the algebraic loops
that leave Gauss-Seidel no order (``AlgebraicLoop``). Pure functions of the wiring and the
declared dependencies; ``l1fmu.cosim.master`` runs what they decide.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal
from collections.abc import Callable

from ..errors import L1fmuError

Algorithm = Literal["gauss-seidel", "jacobi"]
"""The two orderings (docs/architecture.md, "The master")."""


@dataclass(frozen=True)
class Connection:
    """One scalar connection from an output to an input, by slave index and value reference.

    The input is set to ``factor * output + offset`` (SSP's ``LinearTransformation``; a unit
    conversion is one too); the identity by default.
    """

    source: int
    source_vr: int
    target: int
    target_vr: int
    factor: float = 1.0
    offset: float = 0.0

    @property
    def transformed(self) -> bool:
        """Whether the connection changes the value it carries."""
        return self.factor != 1.0 or self.offset != 0.0

REAL_TYPES = ("Real", "Float64", "Float32")
"""Variable types the master connects (FMI 2.0 Real, FMI 3.0 Float64 and Float32)."""

@dataclass(frozen=True)
class Dependencies:
    """Which Real inputs each Real output of a slave depends on directly, by value reference.

    Attributes
    ----------
    step : dict of int to frozenset of int
        While stepping (``ModelStructure/Outputs``): the inputs an output follows without a step
        in between (direct feedthrough). An empty set: the output is a state or a held value.
    initial : dict of int to frozenset of int
        At the start time (``ModelStructure/InitialUnknowns``): the inputs an output's initial
        value is computed from.
    assumed : frozenset of int
        Outputs whose ``Outputs`` entry declares no ``dependencies``: taken as depending on
        every input, as FMI 2.0 (and 3.0) prescribe.
    assumed_initial : frozenset of int
        The same for ``InitialUnknowns``.
    """

    step: dict[int, frozenset[int]]
    initial: dict[int, frozenset[int]]
    assumed: frozenset[int] = frozenset()
    assumed_initial: frozenset[int] = frozenset()

class AlgebraicLoop(L1fmuError):
    """Under Gauss-Seidel, connections close a loop in which every output depends directly
    on the input before it: no order of the components computes it.

    Attributes
    ----------
    loop : list of Connection
        The connections around the loop, each one's target output feeding the next one.
    """

    def __init__(self, loop: list[Connection], message: str):
        self.loop = loop
        super().__init__(message)

def dependency_order(n: int, connections: list[Connection],
                     strength: Callable[[Connection], int] | None = None) -> list[int]:
    """Topological order of the connection graph, cycles broken where it costs least.

    Parameters
    ----------
    n : int
        Number of slaves.
    connections : list of Connection
    strength : callable, optional
        How much it matters that a connection's source comes before its target (0: only
        preferred; higher: more; see ``step_strength`` and ``initial_strength``). Default: 0
        for every connection.

    Returns
    -------
    list of int
        Every slave index once. Each next slave is the first-listed one whose strongest
        connection from a slave not yet placed is weakest; so a slave comes after all of its
        sources unless they form a cycle, and a cycle is broken at its weakest connections,
        at the first-listed slave among equals.
    """
    sources: list[dict[int, int]] = [{} for _ in range(n)]
    for c in connections:
        if c.source != c.target:
            w = 0 if strength is None else strength(c)
            sources[c.target][c.source] = max(w, sources[c.target].get(c.source, w))
    placed: list[int] = []
    remaining = list(range(n))
    while remaining:
        def cost(i: int) -> int:
            return max((w for src, w in sources[i].items() if src not in placed), default=-1)

        pick = min(remaining, key=cost)
        placed.append(pick)
        remaining.remove(pick)
    return placed


def _feeds(deps: Dependencies, vr: int, initial: bool = False) -> list[int]:
    """The outputs (value references) that depend directly on input ``vr``."""
    table = deps.initial if initial else deps.step
    return [out for out, ins in table.items() if vr in ins]


def step_strength(deps: list[Dependencies]) -> Callable[[Connection], int]:
    """For ``dependency_order`` while stepping: 1 for a connection into an input that an output
    of the target follows directly (its source must step first), else 0."""
    return lambda c: 1 if _feeds(deps[c.target], c.target_vr) else 0


def initial_strength(deps: list[Dependencies]) -> Callable[[Connection], int]:
    """For ``dependency_order`` at initialisation: 2 for a connection into an input that an
    initial output of the target declares it depends on, 1 where that is only assumed (no
    ``dependencies`` declared), else 0."""
    def strength(c: Connection) -> int:
        outs = _feeds(deps[c.target], c.target_vr, initial=True)
        if not outs:
            return 0
        return 1 if all(o in deps[c.target].assumed_initial for o in outs) else 2
    return strength


def feedthrough_loop(connections: list[Connection],
                     deps: list[Dependencies]) -> list[Connection] | None:
    """A loop of connections through direct feedthrough, or None.

    The graph's nodes are outputs; a connection from output ``a.y`` into input ``b.u`` links
    ``a.y`` to every output of ``b`` that depends directly on ``b.u`` (``Dependencies.step``).
    A cycle there is an algebraic loop: an output that depends on itself within a step.

    Returns
    -------
    list of Connection or None
        The connections around the first cycle found, in the order the signal goes round.
    """
    edges: dict[tuple[int, int], list[tuple[tuple[int, int], Connection]]] = {}
    for c in connections:
        for out in _feeds(deps[c.target], c.target_vr):
            edges.setdefault((c.source, c.source_vr), []).append(((c.target, out), c))
    state: dict[tuple[int, int], int] = {}    # 1 on the current path, 2 done
    for root in edges:
        if state.get(root):
            continue
        path: list[Connection] = []
        nodes = [root]
        stack = [iter(edges.get(root, []))]
        state[root] = 1
        while stack:
            step = next(stack[-1], None)
            if step is None:
                state[nodes.pop()] = 2
                stack.pop()
                if path:
                    path.pop()
                continue
            node, c = step
            if state.get(node) == 1:
                first = nodes.index(node)
                return path[first:] + [c]
            if state.get(node) == 2:
                continue
            state[node] = 1
            nodes.append(node)
            path.append(c)
            stack.append(iter(edges.get(node, [])))
    return None


def variable_namer(slaves) -> Callable[[int, int], str]:
    """``name(i, vr)``: ``component.variable`` of the Real variable ``vr`` of ``slaves[i]``
    (anything with a ``name`` and ``ports``: slaves, scenario components)."""
    names = [{p.value_reference: p.name for p in s.ports.values() if p.type in REAL_TYPES}
             for s in slaves]
    return lambda i, vr: f"{slaves[i].name}.{names[i].get(vr, f'<value reference {vr}>')}"


def loop_message(loop: list[Connection], deps: list[Dependencies],
                 name: Callable[[int, int], str]) -> str:
    """What an ``AlgebraicLoop`` says: the loop, link by link, and the two ways out."""
    links, assumed = [], []
    for c, after in zip(loop, loop[1:] + loop[:1]):
        out = after.source_vr
        links.append(f"{name(c.source, c.source_vr)} -> {name(c.target, c.target_vr)} "
                     f"(which {name(after.source, out)} depends on)")
        if out in deps[after.source].assumed:
            assumed.append(name(after.source, out))
    text = ("algebraic loop: " + ", ".join(links) + ". Gauss-Seidel cannot order a loop of "
            "direct feedthrough; run it with [algorithm] kind = \"jacobi\" (one step of delay "
            "on every connection)")
    if assumed:
        text += (", or, if the outputs do not depend on those inputs within a step, declare "
                 "it in the FMU's ModelStructure (<Unknown index=\"..\" dependencies=\"\"/>): "
                 + ", ".join(assumed) + " declare no dependencies, so they are taken to depend "
                 "on every input (FMI 2.0)")
    else:
        text += ", or break the loop with a component that holds its output over a step"
    return text
