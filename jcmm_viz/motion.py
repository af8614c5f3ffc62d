"""Section 3.1 and 3.3: the transition model (Eqn 9), the sphere constraint (Eqn 10) and
the least-squares speed model (Eqn 11-12), plus systematic resampling.

Reading of the paper used here (docs/tracker.md):

* Eqn 9, ``x_t = x_{t-1} + v_t, v_t ~ N(mu, Sigma)``: ``Sigma = sigma * I`` with ``sigma`` a
  variance in mm^2 (the paper's "40").
* Eqn 11: ``v_{i,t}`` is the joint's speed, the difference of its estimates; the speed used to
  predict frame t is ``mu_t = v_{i,t-1}`` for ``t < 3`` (0 at t = 1).
* Eqn 12, for ``t >= 3``: per axis, ``mu_t = c . (v_{i,t-1}, v_{F(i),t})`` where ``v_{F(i),t}``
  is the parent's speed at the current frame (known: the parent is estimated first) and the 2
  coefficients ``c`` (the paper's alpha, beta, gamma) are fitted by least squares on the pairs
  ``(v_{i,s-1}, v_{F(i),s}) -> v_{i,s}`` of the last ``window`` frames.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "LeastSquaresSpeed",
    "RidgeSpeed",
    "SpeedModel",
    "SPEED_MODELS",
    "sphere_push",
    "systematic_resample",
    "effective_sample_size",
    "normalise_log_weights",
    "bayes_update",
]

_EYE2 = np.eye(2)
#: Ridge's prior coefficients: the child moves with its parent.
_RIDGE_PRIOR = np.array([0.0, 1.0])


class _SpeedHistory:
    """What both speed models of Eqn 11-12 share: the history of one joint's speeds and its
    parent's, and the Eqn 11 start (mu = 0, then the last speed). A subclass fits Eqn 12
    (:meth:`_fit`) and may bound the result (:meth:`_limit`)."""

    def __init__(self, window: int = 10):
        if window < 2:
            raise ValueError("window must be at least 2")
        self.window = int(window)
        self._own: list[np.ndarray] = []  # v_{i,s} for s = 1, 2, ...
        self._parent: list[np.ndarray] = []  # v_{F(i),s}
        self.coefficients = np.zeros((3, 2))

    def update(self, own_speed: np.ndarray, parent_speed: np.ndarray) -> None:
        """Record ``v_{i,t}`` and ``v_{F(i),t}`` once frame t is estimated (t >= 1)."""
        self._own.append(np.asarray(own_speed, dtype=np.float64).copy())
        self._parent.append(np.asarray(parent_speed, dtype=np.float64).copy())
        keep = self.window + 1
        if len(self._own) > keep:
            del self._own[:-keep]
            del self._parent[:-keep]

    @property
    def frames_seen(self) -> int:
        return len(self._own)

    def predict(self, parent_speed: np.ndarray) -> np.ndarray:
        """mu for the next frame, given the parent's speed ``v_{F(i),t}`` at that frame."""
        parent_speed = np.asarray(parent_speed, dtype=np.float64)
        if not self._own:
            return np.zeros(3)  # Eqn 11, t = 1: v_0 = 0
        last = self._own[-1]
        if len(self._own) < 2:  # Eqn 11, t = 2: constant speed
            return self._limit(last.copy())
        own = np.array(self._own)
        par = np.array(self._parent)
        y = own[1:]  # v_{i,s}
        # Per axis, the regressors (v_{i,s-1}, v_{F(i),s}) as the rows of a (samples, 2) matrix.
        X = np.empty((3, len(y), 2))
        X[..., 0] = own[:-1].T
        X[..., 1] = par[1:].T
        c = self._fit(X, y)
        self.coefficients[:] = c
        return self._limit(c[:, 0] * last + c[:, 1] * parent_speed)

    def _fit(self, X: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Coefficients ``(3, 2)`` per axis from ``X`` ``(3, samples, 2)``, ``y`` ``(samples, 3)``."""
        raise NotImplementedError

    def _limit(self, mu: np.ndarray) -> np.ndarray:
        return mu


class LeastSquaresSpeed(_SpeedHistory):
    """Eqn 12 as written: per axis, ``mu = alpha v_{i,t-1} + beta v_{F(i),t}`` with the
    coefficients fitted by plain least squares (``numpy.linalg.lstsq``, minimum norm when
    under-determined) on the last ``window`` pairs. Unbounded: a near-singular window can
    predict speeds of metres per frame (tests/test_motion.py measures it)."""

    def _fit(self, X: np.ndarray, y: np.ndarray) -> np.ndarray:
        return _least_squares(X, y)


def _least_squares(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per axis the least-squares coefficients ``(3, 2)``, minimum norm when singular."""
    return np.array([np.linalg.lstsq(X[a], y[:, a], rcond=None)[0] for a in range(3)])


class RidgeSpeed(_SpeedHistory):
    """Eqn 12 stabilised: the fit is shrunk towards ``c = (0, 1)`` ("the child moves with its
    parent") by ``ridge`` pseudo-samples (scaled by the regressors' mean square) and the
    speed's norm is capped at ``max_speed`` mm/frame; with few samples it stays near the
    prior instead of exploding. ``ridge`` 0 is plain least squares (minimum norm where the
    window is singular, as :class:`LeastSquaresSpeed`), capped."""

    def __init__(self, window: int = 10, ridge: float = 5.0, max_speed: float = np.inf):
        super().__init__(window)
        self.ridge = float(ridge)
        self.max_speed = float(max_speed)

    def _fit(self, X: np.ndarray, y: np.ndarray) -> np.ndarray:
        if self.ridge == 0.0:  # no prior to make the normal equations regular
            return _least_squares(X, y)
        A = np.empty((3, 2, 2))
        b = np.empty((3, 2, 1))
        for axis in range(3):
            Xa = X[axis]
            lam = self.ridge * max(1.0, float(np.mean(Xa * Xa)))
            A[axis] = Xa.T @ Xa + lam * _EYE2
            b[axis, :, 0] = Xa.T @ y[:, axis] + lam * _RIDGE_PRIOR
        return np.linalg.solve(A, b)[..., 0]

    def _limit(self, mu: np.ndarray) -> np.ndarray:
        norm = math.sqrt(float(mu.dot(mu)))
        if norm > self.max_speed:
            mu = mu * (self.max_speed / norm)
        return mu


#: The ``speed_model`` knob's values and the parts they name.
SPEED_MODELS = {"lsq": LeastSquaresSpeed, "ridge": RidgeSpeed}


def SpeedModel(
    kind: str = "lsq", window: int = 10, ridge: float = 5.0, max_speed: float = np.inf
) -> LeastSquaresSpeed | RidgeSpeed:
    """The speed model the ``speed_model`` knob names: :class:`LeastSquaresSpeed` (``lsq``)
    or :class:`RidgeSpeed` (``ridge``, with ``ridge`` and ``max_speed``)."""
    if kind == "lsq":
        return LeastSquaresSpeed(window)
    if kind == "ridge":
        return RidgeSpeed(window, ridge, max_speed)
    raise ValueError(f"kind must be one of {', '.join(SPEED_MODELS)}")


def sphere_push(
    points: np.ndarray, centre: np.ndarray, radius: float, *, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Eqn 10: move ``(..., 3)`` points radially onto the sphere ``|x - centre| = radius``.

    ``centre`` broadcasts against ``points``. A point at the centre has no direction: it goes
    to a direction drawn from ``rng`` (or +x without one).
    """
    points = np.asarray(points, dtype=np.float64)
    offset = points - centre
    norm = _norm(offset)
    degenerate = norm[..., 0] < 1e-9
    if np.any(degenerate):
        offset = offset.copy()
        if rng is None:
            offset[degenerate] = (1.0, 0.0, 0.0)
        else:
            offset[degenerate] = rng.standard_normal((int(degenerate.sum()), 3))
        norm = _norm(offset)
    return centre + offset * (radius / norm)


def _norm(offset: np.ndarray) -> np.ndarray:
    """``numpy.linalg.norm(offset, axis=-1, keepdims=True)``, the same sums, less overhead."""
    return np.sqrt(np.add.reduce(offset * offset, axis=-1, keepdims=True))


def effective_sample_size(weights: np.ndarray) -> float:
    """``1 / sum w^2`` of normalised weights."""
    return float(1.0 / np.sum(np.square(weights)))


def systematic_resample(weights: np.ndarray, m: int, *, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: ``m`` indices into ``weights`` (normalised, ``(N,)``).

    One uniform draw ``u``; index ``i`` is chosen ``floor(m w_i + frac)`` times, within one
    of ``m w_i``. The indices come out sorted.
    """
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 1 or weights.size == 0:
        raise ValueError("weights must be a non-empty 1-D array")
    cumulative = np.cumsum(weights)
    cumulative /= cumulative[-1]
    positions = (rng.random() + np.arange(m)) / m
    idx = np.searchsorted(cumulative, positions, side="right")
    # A position that rounds to 1.0 must land on the last particle with weight, not past it.
    return np.minimum(idx, np.flatnonzero(weights > 0)[-1])


def normalise_log_weights(log_w: np.ndarray) -> tuple[np.ndarray, bool]:
    """``exp(log_w - max)`` normalised; returns ``(weights, ok)``, ``ok`` False when every
    entry is ``-inf`` or NaN (the weights are then uniform)."""
    log_w = np.asarray(log_w, dtype=np.float64)
    finite = np.isfinite(log_w)
    if not finite.any():
        return np.full(log_w.shape, 1.0 / log_w.size), False
    top = log_w[finite].max()
    w = np.where(finite, np.exp(log_w - top), 0.0)
    return w / w.sum(), True


def bayes_update(prior: np.ndarray, log_likelihoods: np.ndarray) -> tuple[np.ndarray, bool]:
    """Eqn 6: ``w_t ∝ w_{t-1} P(z_t | x_t)``, in logs; returns ``(weights, ok)`` as
    :func:`normalise_log_weights` does. A kept weight of 0 is ``log 0 = -inf``: that particle
    stays at 0."""
    with np.errstate(divide="ignore"):
        log_prior = np.log(prior)
    return normalise_log_weights(log_prior + log_likelihoods)
