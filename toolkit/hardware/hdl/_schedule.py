"""The MAC schedule of the generated tick: how many multipliers share the products.

A tick of the fixed-point dESN needs, per neuron ``r``, the products of its nonzero
hard-coded weights (``W`` and ``W_in``; the bias enters the accumulator as
``b << fs`` without a multiplier) and one Euler product ``a * (tanh - u)``, plus the
``l * sum(N)`` readout products of the ``W_out`` RAM. :class:`MacSchedule` says how many
multiply-accumulate units do them:

``MacSchedule.parallel()``
    one MAC lane per neuron, each doing all of its row's products in the same cycle
    (an adder tree of ``width`` = the longest row), and one readout MAC per state and
    output: the fewest cycles per tick, the most multipliers.
``MacSchedule.per_neuron()``
    one MAC lane per neuron (one product per cycle), readout split over as many lanes
    as the reservoir has (``readout = N_total`` columns would be fully parallel; the
    default splits the readout over ``ceil(sum(N) / lanes_per_readout)``).
``MacSchedule.shared(M)``
    ``M`` lanes, neurons dealt round robin; ``readout`` readout MACs.

``MacSchedule.shared(M, buses=B)`` (``shared-MxR-busB``)
    the same lanes, but with no operand crossbar: each layer's states sit in a ring of
    registers that rotates by one word per cycle, and ``B`` evenly spaced registers of
    each ring are buses wired to the lanes and readout MACs (the input words ``y``, ``r``
    form one more ring with ``ceil(B / 2)`` buses); the lanes are dealt to the layers
    (:func:`layer_rows`), and a lane multiplies the word of the bus its microcode names
    by its own weight, into a per-row accumulator (:func:`bus_programs`).

Every lane issues one slot per clock: a *term* (``width`` products of one row, summed
exactly into the row's wide accumulator) or the *Euler* product of a row whose
pre-activation went through rounding, saturation and the tanh ROM ``EULER_DELAY`` slots
earlier. The static schedule (:func:`lane_programs`) is computed here, in Python, and
becomes the lanes' microcode ROMs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from toolkit._errors import ConfigError, check

#: slots between a row's last term and its Euler product (accumulate, round/fit, ROM read,
#: tanh - u): the lane pipeline of :mod:`toolkit.hardware.hdl._rtl`
EULER_DELAY = 7
#: cycles after a lane's last slot until its state write is visible (microcode read and
#: register, operands, limb products, product, write)
LANE_TAIL = 5
#: cycles from the readout's last step to the latched DAC code (operands, limb products,
#: product, accumulate, registered partial sum, round/fit, registered v * K, DAC map)
READOUT_TAIL = 8


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


@dataclass(frozen=True)
class MacSchedule:
    """How the products of one tick are shared among multiply-accumulate units.

    Parameters
    ----------
    lanes : int or None
        Reservoir MAC lanes (``None``: one per neuron). Neurons are dealt to lanes
        round robin (neuron ``r`` to lane ``r % lanes``).
    width : int or None, default 1
        Products per lane per cycle (``None``: the longest row, i.e. a whole row in one
        cycle, as in a fully parallel design).
    readout : int or None, default None
        Readout MACs per output ``v_j``, each summing a contiguous chunk of the
        ``sum(N)`` states (``None``: as many as ``lanes``, at most ``sum(N)``).
    name : str, default ""
        Label used in reports (default derived from the fields).
    buses : int or None, default None
        Operand buses (``None``: every lane muxes its operands from the state registers,
        a crossbar). With ``B`` buses each lane chooses one of ``B`` broadcast words per
        cycle (needs ``width = 1``).

    Raises
    ------
    ConfigError
        If a count is not a positive integer (or None), or ``buses`` is set with a
        width other than 1.

    Examples
    --------
    >>> MacSchedule.shared(8).label
    'shared-8'
    >>> MacSchedule.parse("shared-12x2") == MacSchedule.shared(12, readout=2)
    True
    >>> MacSchedule.parse("shared-15x2-bus2").buses
    2
    """

    lanes: int | None = None
    width: int | None = 1
    readout: int | None = None
    name: str = ""
    buses: int | None = None

    def __post_init__(self) -> None:
        for field_name in ("lanes", "width", "readout", "buses"):
            v = getattr(self, field_name)
            check(v is None or (_is_int(v) and v >= 1),
                  f"MacSchedule {field_name} = {v!r} must be a positive integer or None")
        check(isinstance(self.name, str), f"MacSchedule name = {self.name!r} must be a string")
        check(self.buses is None or self.width == 1,
              f"MacSchedule buses = {self.buses!r} needs width = 1 (one product per lane per cycle), "
              f"got width = {self.width!r}")

    @classmethod
    def parallel(cls) -> "MacSchedule":
        """One lane per neuron, a whole row per cycle; one readout MAC per state.

        Returns
        -------
        MacSchedule
        """
        return cls(lanes=None, width=None, readout=None, name="parallel")

    @classmethod
    def per_neuron(cls, readout: int | None = None) -> "MacSchedule":
        """One MAC (one product per cycle) per neuron.

        Parameters
        ----------
        readout : int, optional
            Readout MACs per output (default: one per neuron).

        Returns
        -------
        MacSchedule
        """
        return cls(lanes=None, width=1, readout=readout, name="per-neuron")

    @classmethod
    def shared(cls, macs: int, readout: int | None = None, buses: int | None = None) -> "MacSchedule":
        """``macs`` lanes shared by all neurons, one product per cycle each.

        Parameters
        ----------
        macs : int
            Number of reservoir MAC lanes, ``>= 1``.
        readout : int, optional
            Readout MACs per output (default ``macs``).
        buses : int, optional
            Broadcast operand buses instead of the operand crossbar (default: crossbar).

        Returns
        -------
        MacSchedule
        """
        check(_is_int(macs) and macs >= 1, f"MacSchedule.shared macs = {macs!r} must be an integer >= 1")
        name = (f"shared-{macs}" + ("" if readout is None else f"x{readout}")
                + ("" if buses is None else f"-bus{buses}"))
        return cls(lanes=macs, width=1, readout=readout, name=name, buses=buses)

    @classmethod
    def parse(cls, text: str) -> "MacSchedule":
        """The schedule named ``parallel``, ``per-neuron``, ``shared-M`` or ``shared-MxR``,
        optionally followed by ``-busB`` on a shared one (``B`` operand buses).

        Parameters
        ----------
        text : str
            The name (as :attr:`label` writes it).

        Returns
        -------
        MacSchedule

        Raises
        ------
        ConfigError
            For any other text (one line naming it).
        """
        t = str(text).strip().lower()
        if t == "parallel":
            return cls.parallel()
        if t == "per-neuron":
            return cls.per_neuron()
        if t.startswith("shared-"):
            body, sep, nb = t[len("shared-"):].partition("-bus")
            head, _, ro = body.partition("x")
            if (head.isdigit() and (ro == "" or ro.isdigit()) and int(head) >= 1 and (ro == "" or int(ro) >= 1)
                    and (not sep or (nb.isdigit() and int(nb) >= 1))):
                return cls.shared(int(head), readout=int(ro) if ro else None, buses=int(nb) if sep else None)
        raise ConfigError(f"MAC schedule {text!r} is not one of parallel, per-neuron, shared-M, shared-MxR, "
                          f"shared-MxR-busB (M lanes, R readout MACs, B operand buses, integers >= 1)")

    @property
    def label(self) -> str:
        """The name, or one derived from the fields."""
        if self.name:
            return self.name
        return f"lanes-{self.lanes or 'N'}x{self.width or 'row'}-ro{self.readout or 'auto'}"

    def resolve(self, n_total: int, max_row: int) -> tuple[int, int, int]:
        """``(lanes, width, readout)`` for a reservoir of ``n_total`` neurons.

        Parameters
        ----------
        n_total : int
            ``sum(N)``.
        max_row : int
            The most nonzero hard-coded weights of one row (``W`` and ``W_in``).

        Returns
        -------
        tuple of int
        """
        lanes = n_total if self.lanes is None else min(self.lanes, n_total)
        width = max(1, max_row) if self.width is None else self.width
        if self.readout is None:
            readout = n_total if self.width is None else min(lanes, n_total)
        else:
            readout = min(self.readout, n_total)
        return lanes, width, readout


@dataclass(frozen=True)
class Slot:
    """One microcode slot of a lane.

    Attributes
    ----------
    kind : int
        0 idle, 1 term, 2 Euler product.
    row : int
        Local row index in the lane (the neuron ``rows[row]``).
    terms : tuple of (int, int)
        ``(operand index, weight word)`` pairs of a term slot (at most ``width``);
        the operand index runs over ``[u (sum N), y (m), r (m)]``.
    first, last : bool
        First/last term slot of its row.
    bus : int
        The operand bus a term slot reads (bus schedules only; its one term's operand
        is the word that bus carries in this slot).
    """

    kind: int
    row: int = 0
    terms: tuple = ()
    first: bool = False
    last: bool = False
    bus: int = 0


def lane_programs(rows_terms: list, lanes: int, width: int) -> tuple[list, list]:
    """The static slot programs of the lanes.

    Parameters
    ----------
    rows_terms : list of list of (int, int)
        For each neuron, its nonzero ``(operand index, weight word)`` products.
    lanes : int
        Number of lanes.
    width : int
        Products per slot.

    Returns
    -------
    rows : list of list of int
        The neurons of each lane (round robin).
    programs : list of list of Slot
        Each lane's slots; a lane's Euler slot of a row is exactly ``EULER_DELAY`` after
        its last term slot (it has priority, the term stream waits).
    """
    rows = [list(range(j, len(rows_terms), lanes)) for j in range(lanes)]
    programs = []
    for lane_rows in rows:
        chunks: list[tuple[int, tuple[Any, ...], bool, bool]] = []  # (local row, terms, first, last) per slot
        for local, r in enumerate(lane_rows):
            terms = list(rows_terms[r])
            pieces = [terms[i:i + width] for i in range(0, len(terms), width)] or [[]]
            for i, piece in enumerate(pieces):
                chunks.append((local, tuple(piece), i == 0, i == len(pieces) - 1))
        prog: list[Slot] = []
        due: dict[int, int] = {}
        k = 0
        while k < len(chunks) or due:
            s = len(prog)
            if s in due:
                prog.append(Slot(2, row=due.pop(s)))
                continue
            if k < len(chunks):
                local, slot_terms, first, last = chunks[k]
                k += 1
                prog.append(Slot(1, row=local, terms=slot_terms, first=first, last=last))
                if last:
                    due[s + EULER_DELAY] = local
            else:
                prog.append(Slot(0))
        programs.append(prog)
    return rows, programs


@dataclass(frozen=True)
class BusProgram:
    """The static schedule of a bus design (:func:`bus_programs`).

    Attributes
    ----------
    rows : list of list of int
        The neurons of each lane (:func:`layer_rows`).
    programs : list of list of Slot
        Each lane's slots (a term slot has one term, read from bus ``Slot.bus``).
    rings : list of list of int
        The operand indices held by each rotating ring (one ring per layer: its states;
        a last ring: ``y`` and ``r``), in ring order.
    taps : list of (int, int)
        ``(ring, position)`` of each bus: the bus is that register of the ring.
    bus_words : list of list of int
        For each bus, the operand index it carries in each slot.
    readout_steps : list of list of (int, int, int)
        For each readout chunk, ``(slot, bus, column - chunk start)`` of each of its
        columns, in slot order.
    """

    rows: list
    programs: list
    rings: list
    taps: list
    bus_words: list
    readout_steps: list

    @property
    def readout_length(self) -> int:
        """Slots until the readout's last step, plus two (a readout MAC registers the word
        of its bus one cycle after the lanes do)."""
        return 2 + max((st[-1][0] for st in self.readout_steps if st), default=0)


#: the orders a lane's greedy schedule may take its candidate products in (the shortest
#: program wins): the word whose next pass is farthest first, or the row nearest to done first
_RULES = (lambda gap, left, k: (gap, -left, -k),
          lambda gap, left, k: (-left, gap, -k),
          lambda gap, left, k: (gap, left, -k))


def _ring_lane(rows_terms: list, lane_rows: list, buses: int, word: Any, gap: Any, rule: Any) -> list:
    """One lane's greedy program (:func:`bus_programs`) under one candidate order."""
    left = {k: list(rows_terms[r]) for k, r in enumerate(lane_rows)}
    started: set = set()
    due: dict[int, int] = {}
    prog: list[Slot] = []
    s = 0
    while left or due:
        if s in due:
            prog.append(Slot(2, row=due.pop(s)))
            s += 1
            continue
        best = None
        for bus in range(buses):
            g = word(bus, s)
            for k, terms in left.items():
                for i, (gg, _) in enumerate(terms):
                    if gg == g:
                        key = rule(gap(g, s), len(terms), k)
                        if best is None or key > best[0]:
                            best = (key, bus, k, i)
        if best is None:
            empty = [k for k, t in left.items() if not t]
            if empty:  # a row with no products: one zero term
                k = empty[0]
                del left[k]
                due[s + EULER_DELAY] = k
                prog.append(Slot(1, row=k, first=True, last=True))
            else:
                prog.append(Slot(0))
            s += 1
            continue
        _, bus, k, i = best
        term = left[k].pop(i)
        first = k not in started
        started.add(k)
        last = not left[k]
        if last:
            del left[k]
            due[s + EULER_DELAY] = k
        prog.append(Slot(1, row=k, terms=(term,), first=first, last=last, bus=bus))
        s += 1
    return prog


def ring_taps(rings: list, counts: list) -> list:
    """``counts[k]`` evenly spaced ``(ring, position)`` taps of ring ``k`` (at most its length).

    Parameters
    ----------
    rings : list of list of int
        The operand indices of each ring.
    counts : list of int
        Taps per ring.

    Returns
    -------
    list of (int, int)
    """
    return [(k, (b * len(ring)) // min(c, len(ring)))
            for k, (ring, c) in enumerate(zip(rings, counts)) for b in range(min(c, len(ring)))]


def layer_rows(sizes: tuple, lanes: int) -> list:
    """The neurons of each lane when lanes serve one layer each (a bus schedule).

    The lanes are dealt to the layers in proportion to their sizes (largest remainder,
    at least one each), and each layer's neurons round robin to its lanes; so a lane
    reads only its own layer's ring (and the inputs'). With fewer lanes than layers,
    all neurons go round robin to all lanes.

    Parameters
    ----------
    sizes : tuple of int
        Neurons per layer.
    lanes : int
        Number of lanes.

    Returns
    -------
    list of list of int
    """
    n = sum(sizes)
    if lanes < len(sizes):
        return [list(range(j, n, lanes)) for j in range(lanes)]
    share = [max(1, (lanes * k) // n) for k in sizes]
    while sum(share) < lanes:  # the largest remainders get the lanes left
        i = max(range(len(sizes)), key=lambda i: (lanes * sizes[i] / n - share[i], -i))
        share[i] += 1
    while sum(share) > lanes:
        share[max(range(len(sizes)), key=lambda i: share[i])] -= 1
    rows, start = [], 0
    for k, nl in zip(sizes, share):
        nl = min(nl, k)
        rows += [list(range(start + j, start + k, nl)) for j in range(nl)]
        start += k
    return rows


def bus_programs(rows_terms: list, rows: list, chunks: list, rings: list, taps: list) -> BusProgram:
    """The static schedule of lanes fed by rotating operand rings.

    Each ring holds the operand words of one layer and rotates by one word per cycle;
    ``buses`` registers of each ring, evenly spaced, are its buses, so bus ``(k, p)``
    carries ``rings[k][(p + s) % len(rings[k])]`` in slot ``s`` and every word passes
    every bus once per rotation. The word sequence is fixed, so each lane is scheduled
    on its own: in each slot not taken by an Euler product it does one product of one of
    its rows with a word on a bus, choosing the word whose next pass is farthest away
    (then the row with the fewest products left); a readout chunk reads each of its
    columns once, from whichever bus carries it first. The products of a row are summed
    exactly, so their order does not change the result.

    Parameters
    ----------
    rows_terms : list of list of (int, int)
        For each neuron, its nonzero ``(operand index, weight word)`` products.
    rows : list of list of int
        The neurons of each lane (:func:`layer_rows`).
    chunks : list of range
        The readout chunks (:func:`readout_chunks`), columns of ``u``.
    rings : list of list of int
        The operand indices of each ring.
    taps : list of (int, int)
        ``(ring, position)`` of each bus (:func:`ring_taps`).

    Returns
    -------
    BusProgram
    """

    def word(bus: int, s: int) -> int:
        k, p = taps[bus]
        return rings[k][(p + s) % len(rings[k])]

    def gap(g: int, s: int) -> int:  # slots until g is on a bus again after slot s
        return min(((rings[k].index(g) - p - s - 1) % len(rings[k])) + 1
                   for k, p in taps if g in rings[k])

    rows = [list(r) for r in rows]
    programs = [min((_ring_lane(rows_terms, lane_rows, len(taps), word, gap, rule) for rule in _RULES), key=len)
                for lane_rows in rows]
    steps: list[list[tuple[int, int, int]]] = []
    for ch in chunks:
        unread, st, s = set(ch), [], 0
        while unread:
            for bus in range(len(taps)):
                g = word(bus, s)
                if g in unread:
                    unread.discard(g)
                    st.append((s, bus, g - ch.start))
                    break
            s += 1
        steps.append(st)
    length = max([len(p) for p in programs] + [st[-1][0] + 1 for st in steps if st])
    bus_words = [[word(bus, s) for s in range(length)] for bus in range(len(taps))]
    return BusProgram(rows=rows, programs=programs, rings=[list(r) for r in rings], taps=taps,
                      bus_words=bus_words, readout_steps=steps)


def readout_chunks(n_total: int, readout: int) -> list:
    """Contiguous column chunks of the readout MACs of one output.

    Parameters
    ----------
    n_total : int
        ``sum(N)``.
    readout : int
        MACs per output.

    Returns
    -------
    list of range
    """
    size = math.ceil(n_total / readout)
    return [range(s, min(s + size, n_total)) for s in range(0, n_total, size)]


def cycles_per_tick(programs: list, chunks: list, readout_length: int | None = None) -> int:
    """Clock cycles from one tick's start to the earliest next start.

    Parameters
    ----------
    programs : list of list of Slot
        Lane programs (:func:`lane_programs`).
    chunks : list of range
        Readout chunks (:func:`readout_chunks`).
    readout_length : int, optional
        Slots of the readout (default: the longest chunk, one column per slot); a bus
        schedule gives :attr:`BusProgram.readout_length`.

    Returns
    -------
    int
    """
    lanes = max(len(p) for p in programs) + LANE_TAIL
    ro = (max(len(c) for c in chunks) if readout_length is None else readout_length) + READOUT_TAIL
    return max(lanes, ro)
