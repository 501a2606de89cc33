"""Where the loop's contact points are on the face: distance from the head, per strand.

The loop runs from the head sprocket along the return strand to the tail and back along
the carrying strand (``docs/MODEL.md`` section 2); a contact point's ``position`` is its
distance along the loop from the head. On the face both strands run between the same two
ends, so the page and the report figures draw each strand against the distance from the
head: ``position`` itself on the return strand, the loop's remaining length on the carrying
strand.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError

__all__ = ["FACE_STRANDS", "face_distance"]

#: The two strands a face view draws.
FACE_STRANDS = ("carrying", "return")


def face_distance(position, strand) -> np.ndarray:
    """Distance from the head along the face of each contact point, m.

    Parameters
    ----------
    position : array_like, (n,), m
        Along the loop from the head (the result layout's ``position``).
    strand : array_like of str, (n,)
        ``"return"`` or ``"carrying"`` (the result layout's ``strand``).

    Returns
    -------
    ndarray, (n,), m
        0 at the head; the return strand's first point and the carrying strand's last
        point are the head end.

    Raises
    ------
    DataError
        On arrays of different shapes, or a strand other than the two.

    Examples
    --------
    >>> face_distance([0.0, 1.0, 3.0, 4.0], ["return", "return", "carrying", "carrying"])
    array([0., 1., 1., 0.])
    """
    position = np.asarray(position, dtype=float)
    strand = np.asarray(strand).astype(str)
    if position.shape != strand.shape or position.ndim != 1:
        raise DataError(f"position {position.shape} and strand {strand.shape}: expected 1-D "
                        f"arrays of one length")
    odd = sorted(set(strand.tolist()) - set(FACE_STRANDS))
    if odd:
        raise DataError(f"strand {odd[0]!r}: expected one of {', '.join(FACE_STRANDS)}")
    out = np.empty_like(position)
    ret, car = strand == "return", strand == "carrying"
    if ret.any():
        out[ret] = position[ret] - position[ret].min()
    if car.any():
        out[car] = position[car].max() - position[car]
    return out
