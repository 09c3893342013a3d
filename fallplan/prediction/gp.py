"""An exact Gaussian-process regressor with a squared-exponential ARD kernel (numpy and scipy).

k(x, x') = sigma_f^2 exp(-1/2 sum_d ((x_d - x'_d) / l_d)^2) + sigma_n^2 [x = x']

Hyperparameters are fitted by maximising the log marginal likelihood with its analytic gradient
(L-BFGS-B in log space, from the given start and seeded random restarts). The API follows
scikit-learn's estimators: hyperparameters in ``__init__``, ``fit`` returns ``self``, fitted
attributes end with ``_``.
"""

from __future__ import annotations

import inspect

import numpy as np
from scipy.linalg import cho_solve, lapack, solve_triangular

from fallplan.errors import ConfigError, FallplanError
from fallplan.prediction.blas_threads import single_threaded_blas

_LOG_2PI = np.log(2 * np.pi)


class ExactGP:
    """Zero-mean exact GP regression.

    Parameters
    ----------
    lengthscale : float or array of shape (d,)
        Initial (or fixed) length scales l_d, in the units of the inputs.
    signal_variance : float
        Initial sigma_f^2.
    noise_variance : float
        Initial sigma_n^2.
    optimize : bool
        Fit the hyperparameters by maximising the log marginal likelihood.
    n_restarts : int
        Random restarts besides the given start (log-uniform within the bounds).
    random_state : int, numpy.random.Generator or None
        Seeds the restarts.
    lengthscale_bounds, signal_variance_bounds, noise_variance_bounds : (low, high)
        Bounds of the fit; the defaults suit inputs in metres and outputs of a few decimetres.

    Attributes
    ----------
    theta_ : ndarray of shape (d + 2,)
        Fitted log([l_1..l_d, sigma_f^2, sigma_n^2]).
    lengthscale_ : ndarray of shape (d,)
    signal_variance_, noise_variance_ : float
    n_features_in_ : int
        Number of input features d seen in ``fit``; ``predict`` requires the same.
    X_train_ : ndarray of shape (n, d)
    y_train_ : ndarray of shape (n,)
    L_ : ndarray of shape (n, n)
        Lower Cholesky factor of K + sigma_n^2 I.
    alpha_ : ndarray of shape (n,)
        (K + sigma_n^2 I)^-1 y.
    log_marginal_likelihood_value_ : float
        Log marginal likelihood at ``theta_``.
    """

    def __init__(
        self,
        lengthscale=1.0,
        signal_variance: float = 1.0,
        noise_variance: float = 1e-2,
        optimize: bool = True,
        n_restarts: int = 2,
        random_state=None,
        lengthscale_bounds=(0.05, 50.0),
        signal_variance_bounds=(1e-6, 1e3),
        noise_variance_bounds=(1e-6, 1e1),
    ):
        self.lengthscale = lengthscale
        self.signal_variance = signal_variance
        self.noise_variance = noise_variance
        self.optimize = optimize
        self.n_restarts = n_restarts
        self.random_state = random_state
        self.lengthscale_bounds = lengthscale_bounds
        self.signal_variance_bounds = signal_variance_bounds
        self.noise_variance_bounds = noise_variance_bounds

    # -- scikit-learn's parameter protocol ----------------------------------------------------

    @classmethod
    def _get_param_names(cls) -> list[str]:
        return [name for name in inspect.signature(cls.__init__).parameters if name != "self"]

    def get_params(self, deep: bool = True) -> dict:
        """The constructor's parameters by name (``deep`` is accepted for scikit-learn; no nesting)."""
        return {name: getattr(self, name) for name in self._get_param_names()}

    def set_params(self, **params) -> ExactGP:
        """Set constructor parameters by name; returns self."""
        valid = self._get_param_names()
        for name, value in params.items():
            if name not in valid:
                raise ConfigError(f"ExactGP has no parameter {name!r} (parameters: {', '.join(valid)})")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        changed = {
            name: value
            for name, value in self.get_params().items()
            if not _same(value, inspect.signature(type(self).__init__).parameters[name].default)
        }
        return f"ExactGP({', '.join(f'{name}={value!r}' for name, value in changed.items())})"

    # -- hyperparameters -------------------------------------------------------------------

    def _initial_theta(self, n_features: int) -> np.ndarray:
        lengthscale = np.broadcast_to(np.asarray(self.lengthscale, dtype=float), (n_features,))
        values = np.concatenate([lengthscale, [self.signal_variance, self.noise_variance]])
        if np.any(values <= 0) or not np.all(np.isfinite(values)):
            raise ConfigError(f"ExactGP hyperparameters must be finite and > 0, got {values.tolist()}")
        return np.log(values)

    def _log_bounds(self, n_features: int) -> np.ndarray:
        bounds = [self.lengthscale_bounds] * n_features + [self.signal_variance_bounds, self.noise_variance_bounds]
        return np.log(np.array(bounds, dtype=float))

    @staticmethod
    def _unpack(theta: np.ndarray):
        values = np.exp(theta)
        return values[:-2], values[-2], values[-1]

    # -- kernel and likelihood ----------------------------------------------------------------

    @staticmethod
    def _scaled_sq_distances(A: np.ndarray, B: np.ndarray, lengthscale: np.ndarray) -> np.ndarray:
        a, b = A / lengthscale, B / lengthscale
        d2 = np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None] - 2 * a @ b.T
        return np.maximum(d2, 0.0)

    def _cholesky(self, K: np.ndarray) -> np.ndarray:
        """Lower Cholesky factor, adding jitter (from 1e-10 of the mean diagonal, x10) if needed."""
        factor, info = lapack.dpotrf(K, lower=1, clean=1)
        if info == 0:
            return factor
        scale = np.mean(np.diag(K))
        for exponent in range(-10, -1):
            factor, info = lapack.dpotrf(K + (10.0**exponent) * scale * np.eye(len(K)), lower=1, clean=1)
            if info == 0:
                return factor
        raise FallplanError("ExactGP: the kernel matrix is not positive definite even with 1e-2 relative jitter")

    @staticmethod
    def _squared_differences(X: np.ndarray) -> np.ndarray:
        """(d, n, n) squared coordinate differences, computed once per fit."""
        return np.stack([(X[:, d][:, None] - X[:, d][None]) ** 2 for d in range(X.shape[1])])

    def _lml_and_gradient(self, theta: np.ndarray, X: np.ndarray, y: np.ndarray, gradient: bool, D=None):
        lengthscale, signal, noise = self._unpack(theta)
        n = len(X)
        if D is None:
            D = self._squared_differences(X)
        K_f = np.tensordot(-0.5 / lengthscale**2, D, axes=1)
        np.exp(K_f, out=K_f)
        K_f *= signal
        K = K_f.copy()
        K.flat[:: n + 1] += noise
        L = self._cholesky(K)
        alpha = cho_solve((L, True), y, check_finite=False)
        lml = -0.5 * y @ alpha - np.sum(np.log(np.diag(L))) - 0.5 * n * _LOG_2PI
        if not gradient:
            return lml, None
        K_inverse, info = lapack.dpotri(L, lower=1)
        if info != 0:
            raise FallplanError(f"ExactGP: could not invert the kernel matrix (LAPACK info {info})")
        # dpotri fills only the lower triangle of K^-1 (the upper one keeps L's zeros). With
        # W = alpha alpha^T - K^-1, every gradient is 1/2 sum(W * K_f * dK): the full sum of the
        # symmetric K^-1 terms is twice the lower-triangle sum less the diagonal, so the
        # inverse is never symmetrised.
        lower_inverse_K = K_inverse * K_f
        WK = np.outer(alpha, alpha) * K_f - 2.0 * lower_inverse_K
        grad = np.empty(len(theta))
        grad[:-2] = 0.5 * np.tensordot(D, WK, axes=([1, 2], [0, 1])) / lengthscale**2  # D is 0 on the diagonal
        grad[-2] = 0.5 * (np.sum(WK) + np.trace(lower_inverse_K))
        grad[-1] = 0.5 * noise * (alpha @ alpha - np.trace(K_inverse))
        return lml, grad

    def log_marginal_likelihood(self, theta=None, eval_gradient: bool = False):
        """Log marginal likelihood at theta = log([l_1..l_d, sigma_f^2, sigma_n^2]) (None: fitted)."""
        self._check_fitted()
        theta = self.theta_ if theta is None else np.asarray(theta, dtype=float)
        lml, grad = self._lml_and_gradient(theta, self.X_train_, self.y_train_, eval_gradient)
        return (lml, grad) if eval_gradient else lml

    # -- fit and predict ------------------------------------------------------------------------

    def fit(self, X, y) -> ExactGP:
        """Fit to inputs X (n, d) and targets y (n,); returns self."""
        X = np.asarray(X, dtype=float)
        y = np.asarray(y, dtype=float).ravel()
        if X.ndim != 2 or len(X) != len(y) or len(X) == 0:
            raise ConfigError(f"ExactGP.fit needs X (n, d) and y (n,), got {X.shape} and {y.shape}")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
            raise ConfigError("ExactGP.fit: X and y must be finite")
        with single_threaded_blas():
            theta = self._initial_theta(X.shape[1])
            if self.optimize:
                theta = self._optimize(theta, X, y)
            self.theta_ = theta
            self.lengthscale_, self.signal_variance_, self.noise_variance_ = self._unpack(theta)
            self.X_train_, self.y_train_ = X, y
            self.n_features_in_ = X.shape[1]
            K = self.signal_variance_ * np.exp(-0.5 * self._scaled_sq_distances(X, X, self.lengthscale_))
            K.flat[:: len(X) + 1] += self.noise_variance_
            self.L_ = self._cholesky(K)
            self.alpha_ = cho_solve((self.L_, True), y, check_finite=False)
            self.log_marginal_likelihood_value_ = float(
                -0.5 * y @ self.alpha_ - np.sum(np.log(np.diag(self.L_))) - 0.5 * len(X) * _LOG_2PI
            )
        return self

    def _optimize(self, theta0: np.ndarray, X: np.ndarray, y: np.ndarray) -> np.ndarray:
        from scipy.optimize import minimize  # fitting only: prediction does not pay for the import

        bounds = self._log_bounds(X.shape[1])
        rng = np.random.default_rng(self.random_state)
        starts = [np.clip(theta0, bounds[:, 0], bounds[:, 1])]
        starts += [rng.uniform(bounds[:, 0], bounds[:, 1]) for _ in range(self.n_restarts)]

        D = self._squared_differences(X)

        def negative(theta):
            try:
                lml, grad = self._lml_and_gradient(theta, X, y, True, D)
            except FallplanError:
                return np.inf, np.zeros_like(theta)
            return -lml, -grad

        best_theta, best_value = starts[0], np.inf
        for start in starts:
            result = minimize(negative, start, jac=True, method="L-BFGS-B", bounds=bounds)
            if np.isfinite(result.fun) and result.fun < best_value:
                best_theta, best_value = result.x, result.fun
        if not np.isfinite(best_value):
            raise FallplanError("ExactGP: the likelihood could not be evaluated from any start")
        return best_theta

    def predict(self, X, return_std: bool = False, include_noise: bool = False):
        """Predictive mean at X (m, d); with ``return_std`` also the standard deviation.

        ``include_noise`` adds sigma_n^2 to the variance (the predictive distribution of a new
        observation rather than of the latent function).
        """
        self._check_fitted()
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ConfigError(
                f"ExactGP.predict: X has shape {X.shape}, but the GP was fitted with "
                f"n_features_in_ = {self.n_features_in_} features (X must be (m, {self.n_features_in_}))"
            )
        K_star = self.signal_variance_ * np.exp(-0.5 * self._scaled_sq_distances(X, self.X_train_, self.lengthscale_))
        mean = K_star @ self.alpha_
        if not return_std:
            return mean
        v = solve_triangular(self.L_, K_star.T, lower=True, check_finite=False)
        variance = self.signal_variance_ - np.sum(v * v, axis=0)
        if include_noise:
            variance = variance + self.noise_variance_
        return mean, np.sqrt(np.maximum(variance, 0.0))

    def _check_fitted(self) -> None:
        if not hasattr(self, "alpha_"):
            raise FallplanError("ExactGP is not fitted yet: call fit(X, y) first")


def _same(a, b) -> bool:
    try:
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    except (TypeError, ValueError):
        return a is b
