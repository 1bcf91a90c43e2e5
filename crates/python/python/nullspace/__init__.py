"""Learn robot constraints and null-space policies from demonstrations.

The Python face of the nullspace crates (Armesto et al., ICRA 2017): every function is
one call of the Rust library, so results equal the ``nullspace`` command's to the bit on
the same data and seed. See ``docs/python.md`` for a walk-through.
"""

from ._native import (
    ConstraintModel,
    Policy,
    __version__,
    fk,
    import_,
    jacobians,
    learn_constraint,
    learn_policy,
    ncce,
    ncpe,
    npoe,
    nppe,
    nupe,
    read,
    simulate_wiping,
    write,
)

__all__ = [
    "ConstraintModel",
    "Policy",
    "__version__",
    "fk",
    "import_",
    "jacobians",
    "learn_constraint",
    "learn_policy",
    "ncce",
    "ncpe",
    "npoe",
    "nppe",
    "nupe",
    "read",
    "simulate_wiping",
    "write",
]
