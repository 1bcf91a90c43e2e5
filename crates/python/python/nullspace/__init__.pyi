"""Type stubs of ``nullspace`` (SPEC section 11).

Notation (Armesto et al., ICRA 2017): for sample ``n`` the state ``x_n``, the observed
action ``u_n = N_n pi(x_n)`` (its null-space component), the known Jacobian ``J_n = J(x_n)``
(t x q), the constraint ``A_n = Lambda J_n`` with ``Lambda`` (s x t, orthonormal rows) and
the projector ``N_n = I - A_n^+ A_n``. Arrays are float64 numpy arrays of any memory
order (float32 is converted); wrong shapes, NaN and bad files raise ``ValueError``.
"""

from os import PathLike
from typing import Any, Dict, List, Literal, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Array = npt.NDArray[np.float64]
Path = Union[str, PathLike]

__version__: str

def fk(
    robot: str, q: ArrayLike, base: Optional[str] = None, tip: Optional[str] = None
) -> Dict[str, Array]:
    """Forward kinematics of ``robot`` ("iiwa7", "lwr4" or a URDF path) at ``q`` (n,).

    Returns ``position`` (3,), ``rotation`` (3, 3) (columns: the tip frame's axes in the
    base frame), ``geometric_jacobian`` (6, n) (linear, then angular velocity) and
    ``frame_jacobian`` (9, n) = d/dq [p; x_axis; y_axis], as ``nullspace fk --json``.
    """

def jacobians(
    robot: str,
    x: ArrayLike,
    rows: Literal["frame", "geometric", "position"] = "frame",
    base: Optional[str] = None,
    tip: Optional[str] = None,
) -> Array:
    """``J(x_n)`` at the joint positions (the first n columns of ``x`` (N, >= n)): (N, rows, n)."""

def simulate_wiping(
    configs: int = 25,
    constraints: int = 8,
    points: int = 150,
    noise: float = 0.0,
    seed: int = 1,
    robot: str = "iiwa7",
) -> Dict[str, Array]:
    """The wiping task (Section V-A): ``constraints`` tilted surfaces x ``configs`` start
    configurations x ``points`` samples; noise std ``noise |pi_i|`` on the policy.

    Returns the arrays of ``nullspace simulate wiping``: ``x``, ``u = N pi`` (noisy),
    ``jacobian``, ``group``, ``pi``, ``ns_u``, ``lambda``, ``u_obs``, ``ts_u``.
    """

def import_(
    paths: Union[Path, Sequence[Path]],
    robot: Optional[str] = None,
    joints: Optional[Sequence[str]] = None,
    topic: str = "/joint_states",
    velocity: Literal["auto", "recorded", "differentiate"] = "auto",
    smooth: Optional[int] = None,
    allow_gaps: bool = False,
) -> Dict[str, Array]:
    """Joint recordings (ROS 2 bags ``.mcap``, ``.csv``) as ``t``, ``x``, ``u`` and, for
    several files, ``group`` (``nullspace import``). ``import`` is a Python keyword."""

def read(path: Path) -> Dict[str, Array]:
    """A data file (``.npz`` or ``.bin``) as a dict of arrays (SPEC section 7 names)."""

def write(path: Path, arrays: Dict[str, ArrayLike]) -> None:
    """Writes ``arrays`` (``x``, ``u`` required) as a ``.npz`` or ``.bin`` data file."""

class ConstraintModel:
    """The learned ``Lambda_g`` of each constraint set and the fit reports."""

    @property
    def lambdas(self) -> List[Array]:
        """``Lambda_g`` (s, t) of each group, in group order."""
    @property
    def groups(self) -> List[int]:
        """The group ids, ascending."""
    @property
    def reports(self) -> List[Optional[Dict[str, Any]]]:
        """The fit report of each group (the JSON file's ``report``)."""
    @property
    def method(self) -> Optional[str]:
        """``"al-newton"``, ``"eigen"``, ``"spherical-lm"``; ``None`` for given models."""
    def projectors(self, jacobian: ArrayLike, group: Optional[ArrayLike] = None) -> Array:
        """``N̂_n = I - A_n^+ A_n``, ``A_n = Lambda_g J_n``, of each sample: (N, q, q)."""
    def to_json(self) -> str:
        """The learned-constraint file of ``nullspace learn-constraint``."""
    def save(self, path: Path) -> None:
        """Writes the learned-constraint file (JSON)."""
    @classmethod
    def load(cls, path: Path) -> "ConstraintModel":
        """Reads a learned-constraint file, checking every ``Lambda``."""
    @classmethod
    def from_lambdas(cls, lambdas: ArrayLike) -> "ConstraintModel":
        """Given constraints: ``lambdas[g]`` (s, t) is ``Lambda`` of group ``g``."""

def learn_constraint(
    jacobian: ArrayLike,
    u: ArrayLike,
    group: Optional[ArrayLike] = None,
    rows: Optional[int] = None,
    method: Literal["al-newton", "eigen", "spherical-lm"] = "al-newton",
    seed: int = 0,
) -> ConstraintModel:
    """Learns ``Lambda`` of each group (Section III).

    Minimises ``E(Lambda) = 1/2 sum_n ||Lambda J_n u_n||^2 = 1/2 tr(Lambda M Lambda^T)``
    with ``M = sum_n v_n v_n^T``, ``v_n = J_n u_n`` (eq. 11-12), subject to
    ``Lambda Lambda^T = I`` (eq. 14-15). ``rows`` is s (``None``: from the spectrum of M).
    """

class Policy:
    """``pi_hat(x) = sum_m w_m(x) W_m [x; 1] / sum_m w_m(x)``, Gaussian receptive fields
    ``w_m(x) = exp(-1/2 (x - c_m)^T D_m (x - c_m))`` (eq. 19)."""

    @property
    def state_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def models(self) -> int:
        """Number of local models K."""
    @property
    def report(self) -> Dict[str, Any]:
        """The fit report: method, ridge, per-model samples and condition estimates."""
    def predict(self, x: ArrayLike) -> Array:
        """``pi_hat(x_n)`` for each row of ``x`` (N, n): (N, q)."""
    def save(self, path: Path) -> None:
        """Writes the policy file (the CLI's ``.bin``)."""
    @classmethod
    def load(cls, path: Path) -> "Policy":
        """Reads a policy file of ``save`` or ``nullspace learn-policy``."""

def learn_policy(
    x: ArrayLike,
    u: ArrayLike,
    method: Literal["cpl", "ccl"] = "cpl",
    constraints: Union[ConstraintModel, Path, None] = None,
    jacobian: Optional[ArrayLike] = None,
    group: Optional[ArrayLike] = None,
    models: Optional[int] = None,
    width: Optional[float] = None,
    ridge: Optional[float] = None,
    seed: int = 0,
    model: Optional[Literal["local-linear", "global-rbf"]] = None,
    ccl_weights: Literal["squared-norm", "uniform"] = "squared-norm",
) -> Policy:
    """Learns the unconstrained policy (Section IV).

    ``"cpl"`` minimises ``sum_n ||u_n - N̂_n pi_hat(x_n)||^2`` (eq. 17) with the projectors
    of ``constraints`` at ``jacobian``; ``"ccl"`` minimises
    ``sum_n w_n ||u_n - P_n pi_hat(x_n)||^2`` with ``P_n = u_n u_n^T / ||u_n||^2`` and
    ``w_n = ||u_n||^2`` (``ccl_weights="squared-norm"``, for noise of a fixed level) or 1
    (``"uniform"``, the paper's objective, for noise that grows with the motion). ``width``, ``ridge`` and ``model`` left ``None``
    are chosen by 5-fold cross-validation of the held-out residual (over the groups when
    there are several), as ``nullspace learn-policy`` does; ``report["selection"]`` holds
    every candidate's score and the choice.
    """

def nupe(pi: ArrayLike, pi_hat: ArrayLike) -> float:
    """nUPE (eq. 4): ``mean ||pi_n - pi_hat_n||^2 / var(pi)``."""

def ncpe(ns_u: ArrayLike, pi_hat: ArrayLike, projectors: ArrayLike, pi: ArrayLike) -> float:
    """nCPE (eq. 5): ``mean ||ns_u_n - N_n pi_hat_n||^2 / var(pi)``, true ``N_n``."""

def ncce(ns_u: ArrayLike, pi_hat: ArrayLike, pi: ArrayLike) -> float:
    """nCCE (eq. 6): ``mean ||ns_u_n - P_n pi_hat_n||^2 / var(pi)``, ``P_n = û û^T``."""

def nppe(
    pi: ArrayLike, projectors_true: ArrayLike, projectors_hat: ArrayLike, u: ArrayLike
) -> float:
    """nPPE (eq. 7): ``mean ||N_n pi_n - N̂_n pi_n||^2 / var(u)``."""

def npoe(ns_u: ArrayLike, projectors_hat: ArrayLike, u: ArrayLike) -> float:
    """nPOE (eq. 8): ``mean ||ns_u_n - N̂_n ns_u_n||^2 / var(u)``."""
