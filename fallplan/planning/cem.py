"""The cross-entropy method for box-bounded minimisation of a vectorised objective.

Each iteration samples a Gaussian, keeps the elite fraction with the lowest cost, and refits the
Gaussian to the elites; it stops when the KL divergence between consecutive Gaussians falls
below ``kl_stop``, after ``max_iterations``, or when the evaluation budget is spent. The paper's
settings are N = 100, elite fraction 0.1 and KL stop 0.2. Plain CEM can settle in the wrong basin
of a multimodal objective. With ``restarts`` > 1, a uniform screening draw of
``first_population`` points covers the box first, and local searches start from its best
spread-out points (a mixture initialisation), sharing the evaluation budget. A covariance floor
keeps the KL test meaningful.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fallplan.errors import ConfigError

#: Restart seeds from the uniform screening are at least this fraction of the box diagonal apart.
SCREEN_SPACING = 0.15
#: Standard deviation of each restart's first Gaussian, as a fraction of the box size.
RESTART_SPREAD = 1.0 / 6.0


@dataclass(frozen=True)
class CEMConfig:
    population: int = 100
    elite_fraction: float = 0.1
    kl_stop: float = 0.2
    max_iterations: int = 100
    restarts: int = 1
    first_population: int | None = None
    max_evaluations: int | None = None
    covariance_floor: float | tuple[float, ...] = 0.0  # standard deviation per dimension
    path_hints: bool = False  # the planner seeds the first population with the predicted mean paths

    def __post_init__(self):
        if self.population < 2 or not 0 < self.elite_fraction <= 1 or self.max_iterations < 1 or self.restarts < 1:
            raise ConfigError(
                f"CEM: population >= 2, 0 < elite_fraction <= 1, max_iterations >= 1, restarts >= 1; got {self}"
            )

    @property
    def n_elite(self) -> int:
        return max(2, int(round(self.elite_fraction * self.population)))


#: The paper's CEM: N = 100, elite 0.1, KL stop 0.2, the first Gaussian covering the room, nothing
#: else (``max_iterations`` only bounds a run whose KL never falls below 0.2).
PAPER = CEMConfig()
#: What fallplan uses by default: four stratified restarts, a wide first draw with the predicted
#: mean paths among it, a 2,000-evaluation budget and a 5 cm / 0.05 s covariance floor.
ROBUST = CEMConfig(restarts=4, first_population=400, max_evaluations=2000, covariance_floor=0.05, path_hints=True)
#: CEM presets by the name a config or the command line gives.
PRESETS = {"paper": PAPER, "robust": ROBUST}


@dataclass
class CEMResult:
    x: np.ndarray
    value: float
    evaluations: int
    iterations: int
    history: list = field(default_factory=list)  # (restart, iteration, best value, KL)


def gaussian_kl(mean0, cov0, mean1, cov1) -> float:
    """KL(N(mean0, cov0) || N(mean1, cov1))."""
    return _kl_and_logdet(mean0, cov0, mean1, cov1)[0]


def _kl_and_logdet(mean0, cov0, mean1, cov1, logdet0=None) -> tuple[float, float]:
    """:func:`gaussian_kl` and log det(cov1); ``logdet0``, when given, is log det(cov0) from an earlier call."""
    d = len(mean0)
    inverse1 = np.linalg.inv(cov1)
    diff = mean1 - mean0
    if logdet0 is None:
        _, logdet0 = np.linalg.slogdet(cov0)
    _, logdet1 = np.linalg.slogdet(cov1)
    return 0.5 * float(np.trace(inverse1 @ cov0) + diff @ inverse1 @ diff - d + logdet1 - logdet0), logdet1


def sample_covariance(points: np.ndarray) -> np.ndarray:
    """``np.cov(points, rowvar=False)`` of points (n >= 2, d) as a (d, d) matrix, by numpy's own operations.

    The same array layout, mean, product and scaling as numpy's ``cov`` (so the same bits) without
    its argument handling, which costs more than the arithmetic for CEM's ten elites.
    """
    centred = np.array(points, dtype=float).T
    centred -= centred.mean(axis=1)[:, None]
    covariance = np.dot(centred, centred.T)
    covariance *= np.true_divide(1, centred.shape[1] - 1)
    return covariance


class CrossEntropyMethod:
    """Minimise ``objective(X (N, d)) -> (N,)`` (inf where infeasible) over a box.

    Parameters
    ----------
    lower, upper : (d,) bounds
    config : CEMConfig
    initial_mean, initial_cov : optional; default the box centre and a covariance whose
        standard deviations are half the box size (covering it)
    """

    def __init__(self, lower, upper, config: CEMConfig = ROBUST, initial_mean=None, initial_cov=None):
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        if self.lower.shape != self.upper.shape or np.any(self.upper <= self.lower):
            raise ConfigError(f"CEM: need lower < upper, got {self.lower.tolist()} and {self.upper.tolist()}")
        self.config = config
        self.initial_mean = 0.5 * (self.lower + self.upper) if initial_mean is None else np.asarray(initial_mean, float)
        self.initial_cov = (
            np.diag((0.5 * (self.upper - self.lower)) ** 2) if initial_cov is None else np.asarray(initial_cov, float)
        )
        self.floor = np.broadcast_to(np.asarray(config.covariance_floor, float), self.lower.shape) ** 2
        self._floor_matrix, self._jitter = np.diag(self.floor), 1e-12 * np.eye(len(self.lower))

    def _screen(self, objective, rng, n: int, hints):
        """A uniform draw over the box (and the hints); restarts start from its best, spread-out points."""
        draws = max(n - len(hints), self.config.n_elite)
        samples = np.vstack([rng.uniform(self.lower, self.upper, size=(draws, len(self.lower))), hints])
        values = np.asarray(objective(samples), dtype=float)
        spacing = SCREEN_SPACING * np.linalg.norm(self.upper - self.lower)
        starts = []
        for k in np.argsort(np.where(np.isfinite(values), values, np.inf), kind="stable"):
            if not np.isfinite(values[k]) or len(starts) == self.config.restarts:
                break
            if all(np.linalg.norm(samples[k] - samples[j]) > spacing for j in starts):
                starts.append(k)
        best = CEMResult(self.initial_mean.copy(), np.inf, len(samples), 0)
        if starts:
            best.x, best.value = samples[starts[0]].copy(), float(values[starts[0]])
        return [samples[k] for k in starts], best

    def minimize(self, objective, seed=None, hints=None) -> CEMResult:
        """Best point found, its value, and the evaluations and iterations spent.

        ``hints`` (M, d), optional: problem-specific candidates that take M places of the first
        population (a mixture initialisation), e.g. points on the predicted paths.
        """
        config = self.config
        rng = np.random.default_rng(seed)
        hints = (
            np.empty((0, len(self.lower)))
            if hints is None
            else np.clip(np.asarray(hints, float).reshape(-1, len(self.lower)), self.lower, self.upper)
        )
        budget = config.max_evaluations or config.restarts * config.population * config.max_iterations
        if config.restarts == 1:
            starts, cov = [self.initial_mean], self.initial_cov
            best = CEMResult(self.initial_mean.copy(), np.inf, 0, 0)
        else:
            starts, best = self._screen(objective, rng, config.first_population or config.population, hints)
            hints = hints[:0]
            starts = starts or [self.initial_mean]
            cov = np.diag((RESTART_SPREAD * (self.upper - self.lower)) ** 2)
        per_restart = (budget - best.evaluations) // len(starts)
        for restart, mean in enumerate(starts):
            first_population = config.first_population if config.restarts == 1 else None
            result = self._run(
                objective,
                mean,
                cov.copy(),
                rng,
                per_restart,
                restart,
                best.history,
                first_population,
                hints if restart == 0 else hints[:0],
            )
            best.evaluations += result.evaluations
            best.iterations += result.iterations
            if result.value < best.value:
                best.x, best.value = result.x, result.value
        return best

    def _run(self, objective, mean, cov, rng, budget, restart, history, first_population, hints) -> CEMResult:
        config = self.config
        best_x, best_value, evaluations = mean.copy(), np.inf, 0
        logdet = None  # log det(cov), once a KL test has computed it
        for iteration in range(config.max_iterations):
            n = first_population if (iteration == 0 and first_population) else config.population
            n = min(n, budget - evaluations)
            if n < config.n_elite:
                break
            extra = hints if iteration == 0 else hints[:0]
            draws = max(n - len(extra), config.n_elite)  # the hints take part of the first population
            samples = np.clip(rng.multivariate_normal(mean, cov, size=draws, method="cholesky"), self.lower, self.upper)
            if len(extra):
                samples = np.vstack([samples, extra])
            values = np.asarray(objective(samples), dtype=float)
            evaluations += len(samples)
            finite = np.isfinite(values)
            if finite.sum() < 2:
                continue  # nothing feasible yet: draw again from the same Gaussian
            order = np.argsort(np.where(finite, values, np.inf), kind="stable")[
                : min(config.n_elite, int(finite.sum()))
            ]
            elites = samples[order]
            if values[order[0]] < best_value:
                best_x, best_value = samples[order[0]].copy(), float(values[order[0]])
            new_mean = elites.mean(axis=0)
            new_cov = sample_covariance(elites) + self._floor_matrix + self._jitter
            kl, logdet = _kl_and_logdet(mean, cov, new_mean, new_cov, logdet)
            history.append((restart, iteration, best_value, kl))
            mean, cov = new_mean, new_cov
            if kl < config.kl_stop:
                break
        return CEMResult(best_x, best_value, evaluations, iteration + 1)
