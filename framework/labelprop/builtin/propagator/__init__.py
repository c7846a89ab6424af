"""Propagators of the paper's radius vote (:mod:`.vote`).

* ``radius_vote_reference`` (:mod:`.reference`): the vote written plainly (a k-d tree ball query
  and one weighted ``bincount``): the specification the fast one is tested against.
* ``radius_vote`` (:mod:`.fast`): the same labels, fast: the cell search of :mod:`.cells` over the
  reference's spatial index, the query side (:mod:`.query`) with a shortcut for queries with a single
  label in reach, and optionally worker processes (:mod:`.parts`).
"""

from labelprop.builtin.propagator.fast import RadiusVotePropagator
from labelprop.builtin.propagator.reference import RadiusVoteReference
from labelprop.builtin.propagator.vote import RadiusVote

__all__ = ["RadiusVote", "RadiusVotePropagator", "RadiusVoteReference"]
