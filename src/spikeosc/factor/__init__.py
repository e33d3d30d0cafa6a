"""Factorization of a symbolic control law into pools of low input dimension (see core.py)."""

from spikeosc.factor.core import factorize
from spikeosc.factor.errors import FactorizationError
from spikeosc.factor.pools import Factorization, Pool
from spikeosc.factor.robot import factor_robot, law_ranges

__all__ = ["Factorization", "FactorizationError", "Pool", "factor_robot", "factorize", "law_ranges"]
