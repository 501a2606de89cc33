"""The element table of the discrete Kelvin-Voigt chain loop (MODEL.md sections 2, 3, 8).

Elements are numbered in the direction of travel from the head sprocket (public contract):

====================  ====================================================
element               what
====================  ====================================================
0                     head sprocket, lumped with the chain wrapped on it
1 ... Ns              return (lower) strand links, head -> tail
Ns + 1                tail sprocket, lumped with its wrapped chain
Ns + 2 ... 2 Ns + 1   carrying (upper) strand links, tail -> head
====================  ====================================================

Contact point ``i`` is the Kelvin link between element ``i`` and ``(i + 1) mod n``.

Lumping (:func:`lump`) merges ``I0`` adjacent links of each strand into one element (the
last element of a strand takes the remainder when ``I0`` does not divide ``Ns``).
MODEL.md section 8 gives every reduced spring ``k / I0``; that is right between two merged
groups (``I0`` springs from centre to centre) but not next to a sprocket, which stays a
single element: from the sprocket to the centre of the first group there are
``(I0 + 1) / 2`` springs, not ``I0``. With ``k / I0`` there the loop would be
``2 (I0 - 1)`` links too compliant and a reduced observer would see the wrong wave speed
and pretension response. We give each reduced spring the compliance of the chain between
the two element centres it joins (exact series compliance, ``2 k / (I0 + 1)`` next to a
sprocket for uniform links), so that the total series compliance of the loop is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import ConveyorConfig
from ..errors import ModelError, plain

__all__ = ["ElementTable", "STANDARD_GRAVITY", "element_table", "lump", "KINDS"]

#: m/s^2
STANDARD_GRAVITY = 9.80665

#: Element kinds, in loop order.
KINDS = ("head", "return", "tail", "carrying")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ElementTable:
    """Per-element and per-contact parameters of one strand's loop.

    All arrays have shape ``(n,)``. Index ``i`` of an element array is element ``i``;
    index ``i`` of a contact array is contact point ``i`` (between element ``i`` and
    ``(i + 1) mod n``).

    Attributes
    ----------
    mass : ndarray, kg
        Element mass (sprockets: ``J / R**2 + pi R m_chain``).
    dry_mass, coal_mass : ndarray, kg
        Chain-and-scraper and coal parts of ``mass`` (zero coal off the carrying strand).
    resistance : ndarray, N
        Coulomb trough resistance ``W`` at forward motion (zero on sprockets).
    stiffness : ndarray, N/m
        Contact stiffness ``k_i``.
    damping : ndarray, N s/m
        Contact Kelvin damping ``c_i``.
    kind : ndarray of str
        ``"head"``, ``"return"``, ``"tail"`` or ``"carrying"`` per element.
    element_position : ndarray, m
        Position of each element's centre along the loop from the head sprocket's
        departure point, in ``[0, loop_length)``.
    contact_position : ndarray, m
        Position of each contact point along the loop.
    contact_strand : ndarray of str
        ``"return"`` for contacts ``0 .. Ns``, ``"carrying"`` for ``Ns + 1 .. n - 1``.
    contact_origin : ndarray of int
        Index of each contact point in the full (unlumped) model; ``arange(n)`` unless
        lumped.
    element_group : ndarray of int, shape (n_full,)
        For each element of the full model, the element of this table that holds it.
    pretension : float, N
        Tension at rest ``P``.
    head_radius, tail_radius : float, m
        Sprocket effective radii ``R = z pitch / pi``.
    loop_length : float, m
        Length of the loop along the chain.
    I0 : int
        Links per element (1 for the full model).
    """

    mass: np.ndarray
    dry_mass: np.ndarray
    coal_mass: np.ndarray
    resistance: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    kind: np.ndarray
    element_position: np.ndarray
    contact_position: np.ndarray
    contact_strand: np.ndarray
    contact_origin: np.ndarray
    element_group: np.ndarray
    pretension: float
    head_radius: float
    tail_radius: float
    loop_length: float
    I0: int = 1

    def __post_init__(self) -> None:
        n = self.mass.shape[0]
        for name in ("mass", "dry_mass", "coal_mass", "resistance", "stiffness", "damping",
                     "kind", "element_position", "contact_position", "contact_strand",
                     "contact_origin"):
            a = getattr(self, name)
            if a.shape != (n,):
                raise ModelError(f"ElementTable.{name} has shape {a.shape}, expected ({n},)")
            object.__setattr__(self, name, _frozen(a))
        object.__setattr__(self, "element_group", _frozen(self.element_group))
        if n < 4:
            raise ModelError(f"ElementTable needs at least 4 elements, got {n}")
        if np.any(self.mass <= 0):
            raise ModelError(f"ElementTable.mass must be > 0, got min {plain(self.mass.min())}")
        if np.any(self.stiffness <= 0):
            raise ModelError(
                f"ElementTable.stiffness must be > 0, got min {plain(self.stiffness.min())}")
        if np.any(self.damping < 0):
            raise ModelError(
                f"ElementTable.damping must be >= 0, got min {plain(self.damping.min())}")
        if (self.kind == "tail").sum() != 1 or self.kind[0] != "head":
            raise ModelError("ElementTable.kind must have 'head' at element 0 and one 'tail'")

    # ------------------------------------------------------------------ derived sizes
    @property
    def n(self) -> int:
        """Number of elements (= number of contact points)."""
        return int(self.mass.shape[0])

    @property
    def tail_index(self) -> int:
        """Element index of the tail sprocket, ``Ns + 1``."""
        return int(np.flatnonzero(self.kind == "tail")[0])

    @property
    def links_per_strand(self) -> int:
        """Link elements per strand in this table (``Ns / I0`` if lumped)."""
        return self.tail_index - 1

    @property
    def sprocket_indices(self) -> tuple[int, int]:
        """``(0, Ns + 1)``: elements of the head and tail sprockets."""
        return 0, self.tail_index

    @property
    def radii(self) -> np.ndarray:
        """``[R_head, R_tail]``, m."""
        return np.array([self.head_radius, self.tail_radius])

    @classmethod
    def uniform_ring(cls, n: int, *, mass: float, stiffness: float, damping: float = 0.0,
                     pretension: float = 0.0, spacing: float = 1.0) -> ElementTable:
        """A ring of ``n`` equal masses and springs, for closed-form checks.

        Element 0 is labelled the head and element ``n // 2`` the tail; both have zero
        resistance like the links, so the ring is exactly uniform.
        """
        if n < 4 or n % 2:
            raise ModelError(f"uniform_ring needs an even n >= 4, got {n}")
        ns = n // 2 - 1
        kind = np.array(["head"] + ["return"] * ns + ["tail"] + ["carrying"] * ns)
        pos = np.arange(n) * spacing
        return cls(mass=np.full(n, mass), dry_mass=np.full(n, mass), coal_mass=np.zeros(n),
                   resistance=np.zeros(n), stiffness=np.full(n, stiffness),
                   damping=np.full(n, damping), kind=kind, element_position=pos,
                   contact_position=pos + spacing / 2,
                   contact_strand=np.where(np.arange(n) <= ns, "return", "carrying"),
                   contact_origin=np.arange(n), element_group=np.arange(n),
                   pretension=pretension, head_radius=spacing, tail_radius=spacing,
                   loop_length=n * spacing)


def _coal_along_face(cfg: ConveyorConfig, distance_from_head: np.ndarray) -> np.ndarray:
    """Coal load, kg/m of the whole conveyor, at the given distances from the head."""
    profile = cfg.load.profile
    if not profile:
        return np.full(distance_from_head.shape, cfg.load.coal_per_metre)
    d, c = np.array(profile).T
    return np.interp(distance_from_head, d, c)


def element_table(cfg: ConveyorConfig) -> ElementTable:
    """Build the full element table of one strand from a validated configuration.

    Implements MODEL.md sections 2 and 3.

    Parameters
    ----------
    cfg : ConveyorConfig

    Returns
    -------
    ElementTable
        ``n = 2 Ns + 2`` elements.
    """
    ch, cv, fr = cfg.chain, cfg.conveyor, cfg.friction
    ns = cfg.links_per_strand
    n = 2 * ns + 2
    p = ch.pitch
    tail = ns + 1
    r_head = cfg.sprocket_head.pockets * p / np.pi
    r_tail = cfg.sprocket_tail.pockets * p / np.pi

    kind = np.array(["head"] + ["return"] * ns + ["tail"] + ["carrying"] * ns)
    link_dry = p * (ch.mass_per_metre + cv.scraper_mass / (ch.strands * cv.scraper_spacing))

    # positions along the loop from the head's departure point
    wrap_h, wrap_t = np.pi * r_head, np.pi * r_tail
    loop = 2 * ns * p + wrap_h + wrap_t
    j = np.arange(ns)
    contact_pos = np.concatenate([np.arange(ns + 1) * p, ns * p + wrap_t + np.arange(ns + 1) * p])
    elem_pos = np.empty(n)
    elem_pos[0] = loop - wrap_h / 2
    elem_pos[1:tail] = (j + 0.5) * p
    elem_pos[tail] = ns * p + wrap_t / 2
    elem_pos[tail + 1:] = ns * p + wrap_t + (j + 0.5) * p

    dry = np.full(n, link_dry)
    coal = np.zeros(n)
    # carrying element tail + 1 + j sits (j + 0.5) pitches from the tail
    coal[tail + 1:] = p * _coal_along_face(cfg, cv.centre_distance - (j + 0.5) * p) / ch.strands
    for idx, spr, r in ((0, cfg.sprocket_head, r_head), (tail, cfg.sprocket_tail, r_tail)):
        dry[idx] = spr.inertia / ch.strands / r**2 + np.pi * r * ch.mass_per_metre
    resistance = STANDARD_GRAVITY * (fr.chain_trough * dry + fr.coal_trough * coal)
    resistance[[0, tail]] = 0.0

    k = ch.axial_stiffness / p
    return ElementTable(
        mass=dry + coal, dry_mass=dry, coal_mass=coal, resistance=resistance,
        stiffness=np.full(n, k), damping=np.full(n, ch.damping_time * k), kind=kind,
        element_position=elem_pos, contact_position=contact_pos,
        contact_strand=np.where(np.arange(n) <= ns, "return", "carrying"),
        contact_origin=np.arange(n), element_group=np.arange(n),
        pretension=cv.pretension, head_radius=r_head, tail_radius=r_tail, loop_length=loop)


def lump(table: ElementTable, I0: int) -> ElementTable:
    """Merge ``I0`` adjacent links of each strand into one element (MODEL.md section 8).

    Masses and resistances add; each reduced spring gets the series compliance of the
    chain between the centres of the two elements it joins (see the module docstring for
    why this departs from MODEL.md's ``k / I0`` next to the sprockets); damping follows
    with the compliance-weighted damping time, exact for ``c = beta k``. The reduced
    contact point ``j`` stands at original contact ``contact_origin[j]``: every ``I0``-th
    original one, and each strand's end.

    Any ``I0 <= Ns`` works: each strand is cut into ``g = ceil(Ns / I0)`` groups of ``I0``
    consecutive links in the direction of travel, the last group of the strand taking the
    remainder ``Ns - (g - 1) I0`` (fewer links, so a lighter, stiffer element). Masses,
    resistances and the series compliance stay exact whatever the group sizes, since
    they are sums over the merged links.

    Parameters
    ----------
    table : ElementTable
        A full (unlumped) table.
    I0 : int
        Links per reduced element, ``1 <= I0 <= Ns``.

    Returns
    -------
    ElementTable
        ``N' = 2 + 2 ceil(Ns / I0)`` elements; ``table`` itself when ``I0 == 1``.

    Raises
    ------
    ModelError
        If ``I0 < 1``, ``I0 > Ns``, or ``table`` is already lumped.
    """
    if isinstance(I0, bool) or not isinstance(I0, (int, np.integer)) or I0 < 1:
        raise ModelError(f"I0 = {plain(I0)}: expected an integer >= 1")
    I0 = int(I0)
    if I0 == 1:
        return table
    if table.I0 != 1:
        raise ModelError(f"lump: the table is already lumped (I0 = {table.I0}); "
                         "lump the full model")
    ns = table.links_per_strand
    if I0 > ns:
        raise ModelError(f"I0 = {I0} is more than the Ns = {ns} links of a strand; "
                         f"expected 1 .. {ns}")
    n = table.n
    tail = table.tail_index
    g = -(-ns // I0)  # groups per strand; the last one takes the remainder
    # element -> group map: head 0, return groups 1..g, tail g+1, carrying g+2..2g+1
    group = np.empty(n, dtype=int)
    group[0] = 0
    group[1:tail] = 1 + np.arange(ns) // I0
    group[tail] = g + 1
    group[tail + 1:] = g + 2 + np.arange(ns) // I0
    m = 2 * g + 2

    def add(a: np.ndarray) -> np.ndarray:
        return np.bincount(group, weights=a, minlength=m)

    size = np.bincount(group, minlength=m)
    elem_pos = add(table.element_position) / size
    elem_pos[0] = table.element_position[0]

    # compliance of each original contact; interior contacts of a group split half/half
    comp = 1.0 / table.stiffness
    beta = table.damping / table.stiffness
    left = group  # element i sits left of contact i
    right = np.roll(group, -1)
    interior = left == right
    boundary = ~interior
    # the reduced contact j is the boundary contact between group j and j+1
    bidx = np.flatnonzero(boundary)
    order = np.argsort(left[bidx])
    bidx = bidx[order]
    if bidx.size != m:
        raise ModelError("lump: internal error, boundary contacts do not match groups")
    half = np.bincount(left[interior], weights=comp[interior] / 2, minlength=m)
    half_b = np.bincount(left[interior], weights=(comp * beta)[interior] / 2, minlength=m)
    new_comp = comp[bidx] + half + np.roll(half, -1)
    new_beta = (comp[bidx] * beta[bidx] + half_b + np.roll(half_b, -1)) / new_comp
    new_k = 1.0 / new_comp

    kind = np.array(["head"] + ["return"] * g + ["tail"] + ["carrying"] * g)
    return ElementTable(
        mass=add(table.mass), dry_mass=add(table.dry_mass), coal_mass=add(table.coal_mass),
        resistance=add(table.resistance), stiffness=new_k, damping=new_beta * new_k,
        kind=kind, element_position=elem_pos, contact_position=table.contact_position[bidx],
        contact_strand=table.contact_strand[bidx], contact_origin=bidx,
        element_group=group, pretension=table.pretension, head_radius=table.head_radius,
        tail_radius=table.tail_radius, loop_length=table.loop_length, I0=I0)
