"""Goal-conditioned motion models: per goal, one ExactGP per output step (dx, dy) given (x, y).

The paper's model is a zero-mean GP on zeta_t -> zeta_{t+1} - zeta_t. Away from the training
data a zero-mean GP predicts steps shrinking to zero; ``prior_mean="goal_directed"`` instead fits
the GP to the residual of a step of the training data's mean length towards the goal.

Calibration on held-out walks: ``fit`` keeps ``validation_fraction`` of each goal's walks out of
the GPs and, on them, measures the standardised step residuals z = (step - mu) / sigma. Their
mean square is ``variance_scale_``; the GPs' predictive variances are multiplied by the mean
square of the z of the held-out steps taken at a similar distance from the goal
(``variance_scales_`` at ``variance_distances_``, see :meth:`MotionModel.calibrate`), so that a
step's predictive spread matches unseen walks along the whole walk: the GPs' noise is one
number per goal, while the steps of the last metre, where the patient slows down into the goal,
deviate from the mean with about half the variance of those in the open room (paper5: scales
0.79 at 0.30 m from the goal to 1.77 at 2.6 m). ``step_correlation_`` is the persistence
of a patient's deviation from the mean step that the sampler's AR(1) step noise uses, chosen so
that the spread of the position 2 s ahead matches them too (see :meth:`MotionModel.calibrate`);
``step_correlations_`` is the same per distance group: a patient steers a deviation out as the
goal nears (paper5: rho 0.92 at 2.6 m from the goal, 0.80 at 1.4 m, 0.54 at 0.75 m, 0.11 at
0.30 m), where a persistent deviation would carry a sample past its goal.
The steps learned are those a walk takes between two of its walking points up to, not from, the
point where it has arrived (:func:`walk_steps`): where walks end, the GPs would otherwise learn a
zero step (every walk's last), stop short of the goal and creep into it.
The predictive density of a position is a Gaussian per goal over the sampled futures whose
covariance is the samples' times ``position_scale_`` plus ``position_floor_m2_`` (m^2, per axis)
(a Student t with ``position_dof_`` degrees of freedom, rather than a Gaussian, per goal),
all learned by maximum likelihood of the positions 2 s ahead of walks the GPs have not seen (the
held-out walks and the cross-fitted folds of the rest,
:func:`fallplan.prediction.evaluation.calibrate_position_density`): the scale is how much wider
patients spread than the samples (times the patient's distance from the goal to the power
``position_scale_exponent_``), the floor what the samples cannot represent; the samples that
have finished their walk have a floor of their own, ``position_floor_finished_m2_``, the scatter of
where patients stop about the goal (the generator's goal jitter), and
``position_floor_finished_slope_m2_`` its growth per metre of the patient's distance from the goal
(paper5: 3.6e-4 m^2 + 4.9e-3 m^2 per m, against 1.5e-4 m^2 on the way): the finished
samples' components are that variance alone, not their spread
(:func:`fallplan.prediction.evaluation.finished_variance`; None in model folders from before it,
whose finished components are their spread plus the floor). ``pauses_`` is where the training
walks stop mid-walk (:class:`fallplan.prediction.pauses.PauseModel`, on the walks the GPs learn
from), which the sampler replays. ``step_changes_`` is how much a walk's step changes from one step
to the next, along its direction of travel and across it (the root mean square per distance group,
learned on the held-out walks; paper10: across 0.03 m within 0.2 m of the goal, where the walks
brake on their final approach, about 0.06-0.07 m beyond), with which the sampler tells a sample's
steady course from its step noise when it takes its headings (see :mod:`fallplan.prediction.sampler`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from fallplan.errors import ConfigError, FallplanError
from fallplan.fallrisk import WALKING
from fallplan.io import atomic_path, read_npz, read_yaml, reading
from fallplan.prediction.gp import ExactGP
from fallplan.prediction.pauses import PauseModel

PRIOR_MEANS = ("zero", "goal_directed")
#: The saved description's format: from 2 on, every key of ``SAVED_KEYS`` is required (a truncated file
#: is refused rather than read with the defaults that older model folders, without ``format``, get).
SAVE_FORMAT = 2
SAVED_KEYS = (
    "goals",
    "goal_xy",
    "mean_step",
    "max_points",
    "prior_mean",
    "n_restarts",
    "seed",
    "validation_fraction",
    "variance_scale",
    "variance_distances",
    "variance_scales",
    "step_correlation",
    "step_correlations",
    "position_floor_m2",
    "position_floor_finished_m2",
    "position_scale",
    "position_dof",
    "position_floor_finished_slope_m2",
    "position_scale_exponent",
)
#: The predictive density's variance floor (m^2 per axis) of an uncalibrated model.
POSITION_FLOOR_M2 = 1e-4
#: Consecutive waypoints lie ~0.3 m apart along a path; shorter length scales only memorise them.
LENGTHSCALE_BOUNDS_M = (0.25, 20.0)
#: The held-out steps are split into this many groups of equal size by their distance from the
#: goal; each group's mean square of z is the variance scale at its median distance.
VARIANCE_DISTANCE_GROUPS = 4


def walking_transitions(trajectories) -> tuple[np.ndarray, np.ndarray]:
    """Inputs zeta_t (n, 2) and steps zeta_{t+1} - zeta_t (n, 2) of the walking samples."""
    pairs = [walk_steps(trajectory) for trajectory in trajectories]
    if not pairs:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack([p[0] for p in pairs]), np.vstack([p[1] for p in pairs])


def walk_steps(trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 2) of a trajectory's walking points and the steps taken from them (n, 2).

    The walk's last point, where it has arrived, is left out: the "step" from it to the turn or
    the standing that follows is no step of the walk (its length is 0), and learned as one it
    would teach the models to stop short of the goal and creep into it, steps later than walks do.
    """
    walking = np.flatnonzero(trajectory.activity[:-1] == WALKING)
    if len(walking) and not np.any(trajectory.activity[walking[-1] + 1 :] == WALKING):
        walking = walking[:-1]
    return trajectory.xy[walking], trajectory.xy[walking + 1] - trajectory.xy[walking]


class MotionModel:
    """Per-goal GP step models of one mode (unaided or aided).

    Parameters
    ----------
    max_points : int
        At most this many transitions per GP (a seeded subsample beyond), which keeps the exact
        GP's O(n^3) fit to seconds.
    prior_mean : {"zero", "goal_directed"}
    n_restarts : int
        Hyperparameter restarts per GP.
    seed : int
    validation_fraction : float in [0, 1)
        Share of each goal's walks held out of the GPs to calibrate the variance and the step
        correlation (default 0: no calibration, ``variance_scale_`` 1 and ``step_correlation_``
        0, the models as before; ``fallplan train --validation-fraction 0.2`` calibrates).

    Attributes
    ----------
    goals_ : list of goal names
    gps_ : dict goal -> (ExactGP for dx, ExactGP for dy)
    variance_scale_ : float
        Mean square of the held-out z.
    variance_distances_, variance_scales_ : ndarray (VARIANCE_DISTANCE_GROUPS,)
        Distances from the goal (m, increasing) and the variance scale there (linear between them,
        constant beyond); ``variance_scale_`` everywhere for models saved without them.
    step_correlation_ : float in [0, 1)
    step_correlations_ : ndarray (VARIANCE_DISTANCE_GROUPS,)
        rho at ``variance_distances_`` (linear between them, constant beyond; see :meth:`calibrate`);
        ``step_correlation_`` everywhere for models saved without them.
    position_floor_m2_, position_scale_, position_dof_, position_floor_finished_m2_ : float
        The predictive density's variance floor, the scale of its samples' covariance, its
        components' degrees of freedom (infinite: Gaussians) and the floor of the samples that have
        finished their walk (see the module docstring; set by
        :func:`fallplan.prediction.training.train_models` when it has a room to sample in).
    position_floor_finished_slope_m2_ : float or None
        The growth of the finished samples' variance per metre of the patient's distance from the
        goal (None: the finished components are their spread plus the floor).
    position_scale_exponent_ : float
        How the scale of the samples' covariance grows with the patient's distance from the goal:
        ``position_scale_`` times the distance (m, at least ``POSITION_SCALE_MIN_DISTANCE_M`` of
        :mod:`fallplan.prediction.evaluation`) to this power (0: the same scale everywhere, as in
        model folders from before it).
    pauses_ : PauseModel or None
        Where and for how long the training walks (those the GPs learn from) pause mid-walk.
    validation_walks_ : dict goal -> list of Trajectory
        The held-out walks of the last :meth:`fit` (not saved).
    """

    def __init__(
        self,
        max_points: int = 600,
        prior_mean: str = "zero",
        n_restarts: int = 1,
        seed: int = 0,
        validation_fraction: float = 0.0,
    ):
        if prior_mean not in PRIOR_MEANS:
            raise ConfigError(f"prior_mean must be one of {PRIOR_MEANS}, got {prior_mean!r}")
        if max_points < 10:
            raise ConfigError(f"max_points must be >= 10, got {max_points}")
        self.max_points = max_points
        self.prior_mean = prior_mean
        if not 0 <= validation_fraction < 1:
            raise ConfigError(f"validation_fraction must be in [0, 1), got {validation_fraction}")
        self.n_restarts = n_restarts
        self.seed = seed
        self.validation_fraction = validation_fraction

    def fit(self, trajectories_by_goal: dict, goal_positions: dict) -> MotionModel:
        """Fit one pair of GPs per goal.

        Parameters
        ----------
        trajectories_by_goal : dict goal name -> list of Trajectory
        goal_positions : dict goal name -> (2,) goal position (for the goal-directed mean)
        """
        self.goals_ = sorted(trajectories_by_goal)
        self.goal_xy_ = {g: np.asarray(goal_positions[g], dtype=float) for g in self.goals_}
        self.gps_, self.mean_step_ = {}, {}
        rng = np.random.default_rng(self.seed)
        split_rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(1)[0])
        validation, training = {}, {}
        for goal in self.goals_:
            walks = list(trajectories_by_goal[goal])
            held = int(np.floor(self.validation_fraction * len(walks))) if len(walks) >= 5 else 0
            out = set(split_rng.choice(len(walks), held, replace=False).tolist()) if held else set()
            validation[goal] = [w for k, w in enumerate(walks) if k in out]
            training[goal] = [w for k, w in enumerate(walks) if k not in out]
            X, Y = walking_transitions(training[goal])
            if len(X) < 5:
                raise FallplanError(f"goal {goal!r}: only {len(X)} walking steps to learn from")
            if len(X) > self.max_points:
                keep = np.sort(rng.choice(len(X), self.max_points, replace=False))
                X, Y = X[keep], Y[keep]
            self.mean_step_[goal] = float(np.mean(np.linalg.norm(Y, axis=1)))
            residual = Y - self._prior(goal, X)
            self.gps_[goal] = tuple(
                ExactGP(
                    lengthscale=[0.5, 0.5],
                    signal_variance=max(np.var(residual[:, k]), 1e-4),
                    noise_variance=1e-3,
                    n_restarts=self.n_restarts,
                    random_state=int(rng.integers(2**31)),
                    lengthscale_bounds=LENGTHSCALE_BOUNDS_M,
                ).fit(X, residual[:, k])
                for k in range(2)
            )
        self.variance_scale_, self.step_correlation_, self.step_correlations_ = 1.0, 0.0, np.zeros(1)
        self.variance_distances_, self.variance_scales_ = np.zeros(1), np.ones(1)
        self.position_floor_m2_, self.position_scale_, self.position_dof_ = POSITION_FLOOR_M2, 1.0, np.inf
        self.position_floor_finished_m2_, self.position_floor_finished_slope_m2_ = POSITION_FLOOR_M2, None
        self.step_changes_ = None
        self.position_scale_exponent_ = 0.0
        self.pauses_ = PauseModel().fit(training, self.goals_)
        self.validation_walks_ = validation
        self.calibrate(validation)
        return self

    #: Lead (steps) over which the step correlation is matched: the spread of the sum of this
    #: many consecutive steps, i.e. of the position this far ahead (2 s at dt = 0.5 s).
    CALIBRATION_LEAD = 4

    def calibrate(self, trajectories_by_goal: dict) -> MotionModel:
        """Set the variance scales and ``step_correlation_`` from walks the GPs have not seen.

        ``variance_scale_`` is the mean square of the standardised residuals z, and
        ``variance_scales_`` the same of each of ``VARIANCE_DISTANCE_GROUPS`` equal groups of
        steps by their distance from the goal, at the groups' median distances
        (``variance_distances_``). ``step_correlation_`` is the rho of an AR(1) process whose sum
        over ``CALIBRATION_LEAD`` consecutive steps has the variance that the sums of the held-out
        z, standardised by those scales, have (so the predicted spread of the position that far
        ahead matches unseen walks; a lag-1 estimate misses that a patient's deviation, such as
        walking faster than most, lasts longer than one AR(1) decay). ``step_correlations_`` is that
        rho of the windows that start in each distance group (``step_correlation_`` for a group of
        fewer than 20). ``step_changes_`` (groups, 2) is the root mean square of the change from one
        step of a walk to its next, along the first step's direction and across it, of the pairs of
        steps around a point in each distance group (see :func:`_step_changes_by_distance`). Leaves all
        as they are when the walks have fewer than 20 such windows.
        """
        lead = self.CALIBRATION_LEAD
        residuals, distances, changes = [], [], []
        for goal, walks in trajectories_by_goal.items():
            for walk in walks:
                xy, steps = walk_steps(walk)
                if len(xy) < lead:
                    continue
                changes.append(_step_changes(xy, steps, self._goal_distance(goal, xy)))
                mean, std = self._predict_uncalibrated(goal, xy)
                residuals.append((steps - mean) / std)
                distances.append(self._goal_distance(goal, xy))
        if sum(len(z) - lead + 1 for z in residuals) * 2 < 20:
            return self
        squares, all_distances = np.concatenate(residuals) ** 2, np.concatenate(distances)
        self.variance_scale_ = float(np.mean(squares))
        self.variance_distances_, self.variance_scales_ = _scales_by_distance(all_distances, squares)
        window = np.ones(lead)
        sums, starts = [], []
        for z, distance in zip(residuals, distances):
            z = z / np.sqrt(self._variance_scale_at(distance))[:, None]
            sums.extend(np.convolve(z[:, k], window, mode="valid") for k in range(2))
            starts.extend([distance[: len(z) - lead + 1]] * 2)
        sums, starts = np.concatenate(sums), np.concatenate(starts)
        self.step_correlation_ = _ar1_correlation_for_sum_variance(float(np.mean(sums**2)), lead)
        self.step_correlations_ = _correlations_by_distance(
            sums, _distance_group(all_distances, starts), len(self.variance_distances_), lead, self.step_correlation_
        )
        self.step_changes_ = _step_changes_by_distance(np.concatenate(changes), all_distances)
        return self

    def _goal_distance(self, goal: str, xy: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(xy, dtype=float).reshape(-1, 2) - self.goal_xy_[goal], axis=1)

    def _variance_scale_at(self, distance: np.ndarray) -> np.ndarray:
        """The variance scale (N,) at distances (N,) from the goal (see ``variance_scales_``)."""
        scales = getattr(self, "variance_scales_", None)
        if scales is None or len(scales) < 2:
            return np.full(len(distance), float(getattr(self, "variance_scale_", 1.0)))
        return np.interp(distance, self.variance_distances_, scales)

    def _prior(self, goal: str, xy: np.ndarray) -> np.ndarray:
        if self.prior_mean == "zero":
            return np.zeros_like(xy)
        offset = self.goal_xy_[goal] - xy
        distance = np.linalg.norm(offset, axis=1, keepdims=True)
        step = np.minimum(self.mean_step_[goal], distance)
        return offset / np.maximum(distance, 1e-9) * step

    def predict_step(self, goal: str, xy: np.ndarray, include_noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Mean (N, 2) and standard deviation (N, 2) of the next step from positions xy (N, 2).

        The standard deviation is the GPs' times the square root of the variance scale at the
        position's distance from the goal (see ``variance_scales_``).
        """
        mean, std = self._predict_uncalibrated(goal, xy, include_noise)
        return mean, std * np.sqrt(self._variance_scale_at(self._goal_distance(goal, xy)))[:, None]

    def _predict_uncalibrated(self, goal: str, xy, include_noise: bool = True):
        self._check_goal(goal)
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        mean, std = np.empty_like(xy), np.empty_like(xy)
        for k, gp in enumerate(self.gps_[goal]):
            mean[:, k], std[:, k] = gp.predict(xy, return_std=True, include_noise=include_noise)
        return mean + self._prior(goal, xy), std

    def _check_goal(self, goal: str) -> None:
        if not hasattr(self, "gps_"):
            raise FallplanError("MotionModel is not fitted yet")
        if goal not in self.gps_:
            raise FallplanError(f"no motion model for goal {goal!r} (goals: {', '.join(self.goals_)})")

    # -- persistence: npz (training data, hyperparameters) + YAML --------------------------------

    def save(self, directory: str | Path, name: str, extra: dict | None = None) -> None:
        """Write ``NAME.npz`` and ``NAME.yaml`` in ``directory`` (no pickle)."""
        directory = Path(directory)
        arrays = {}
        for i, goal in enumerate(self.goals_):
            for k, gp in enumerate(self.gps_[goal]):
                arrays[f"g{i}_{k}_X"] = gp.X_train_
                arrays[f"g{i}_{k}_y"] = gp.y_train_
                arrays[f"g{i}_{k}_theta"] = gp.theta_
        if getattr(self, "pauses_", None) is not None:
            arrays.update(self.pauses_.to_arrays())
        description = {
            "format": SAVE_FORMAT,
            "goals": self.goals_,
            "goal_xy": {g: self.goal_xy_[g].tolist() for g in self.goals_},
            "mean_step": self.mean_step_,
            "max_points": self.max_points,
            "prior_mean": self.prior_mean,
            "n_restarts": self.n_restarts,
            "seed": self.seed,
            "validation_fraction": self.validation_fraction,
            "variance_scale": self.variance_scale_,
            "variance_distances": np.asarray(getattr(self, "variance_distances_", np.zeros(1))).tolist(),
            "variance_scales": np.asarray(getattr(self, "variance_scales_", np.ones(1))).tolist(),
            "step_correlation": self.step_correlation_,
            "step_correlations": np.asarray(
                getattr(self, "step_correlations_", [self.step_correlation_]), dtype=float
            ).tolist(),
            "position_floor_m2": getattr(self, "position_floor_m2_", POSITION_FLOOR_M2),
            "position_floor_finished_m2": getattr(
                self, "position_floor_finished_m2_", getattr(self, "position_floor_m2_", POSITION_FLOOR_M2)
            ),
            "position_scale": getattr(self, "position_scale_", 1.0),
            "position_dof": float(getattr(self, "position_dof_", np.inf)),
            "position_floor_finished_slope_m2": getattr(self, "position_floor_finished_slope_m2_", None),
            "step_changes": None if getattr(self, "step_changes_", None) is None else self.step_changes_.tolist(),
            "position_scale_exponent": float(getattr(self, "position_scale_exponent_", 0.0)),
            **(extra or {}),
        }
        with atomic_path(directory / f"{name}.npz") as temporary, open(temporary, "wb") as handle:
            np.savez(handle, **arrays)
        with atomic_path(directory / f"{name}.yaml") as temporary:
            temporary.write_text(yaml.safe_dump(json.loads(json.dumps(description)), sort_keys=False))

    @staticmethod
    def load(directory: str | Path, name: str) -> MotionModel:
        directory = Path(directory)
        description = read_yaml(directory / f"{name}.yaml", f"motion model {name!r}")
        data = read_npz(directory / f"{name}.npz", f"motion model {name!r}")
        with reading(directory / f"{name}.yaml", f"motion model {name!r}"):
            return MotionModel._from_saved(description, data)

    @staticmethod
    def _from_saved(description: dict, data: dict) -> MotionModel:
        if description.get("format", 1) >= SAVE_FORMAT:
            missing = [key for key in SAVED_KEYS if key not in description]
            if missing:
                raise KeyError(missing[0])  # a truncated description, read as "cannot read ... (missing ...)"
        model = MotionModel(
            description["max_points"],
            description["prior_mean"],
            description["n_restarts"],
            description["seed"],
            # model folders from before the calibration: no held-out walks, no calibration
            description.get("validation_fraction", 0.0),
        )
        model.variance_scale_ = float(description.get("variance_scale", 1.0))
        # model folders from before the distance groups: one scale everywhere
        model.variance_distances_ = np.array(description.get("variance_distances", [0.0]), dtype=float)
        model.variance_scales_ = np.array(description.get("variance_scales", [model.variance_scale_]), dtype=float)
        if model.variance_distances_.shape != model.variance_scales_.shape:
            raise ConfigError(
                f"variance_distances and variance_scales differ in length ({len(model.variance_distances_)}"
                f" and {len(model.variance_scales_)})"
            )
        model.step_correlation_ = float(description.get("step_correlation", 0.0))
        # model folders from before the persistence by distance: one rho everywhere
        model.step_correlations_ = np.array(
            description.get("step_correlations", [model.step_correlation_]), dtype=float
        )
        if len(model.step_correlations_) not in (1, len(model.variance_distances_)):
            raise ConfigError(
                f"step_correlations has {len(model.step_correlations_)} values for"
                f" {len(model.variance_distances_)} variance_distances"
            )
        model.position_floor_m2_ = float(description.get("position_floor_m2", POSITION_FLOOR_M2))
        # model folders from before the finished samples' own floor: the one floor for all
        model.position_floor_finished_m2_ = float(
            description.get("position_floor_finished_m2", model.position_floor_m2_)
        )
        # model folders from before the growth with the distance: the finished samples' spread plus the floor
        slope = description.get("position_floor_finished_slope_m2")
        model.position_floor_finished_slope_m2_ = None if slope is None else float(slope)
        # model folders from before the step changes: the sampler smooths its headings as it did before them
        changes = description.get("step_changes")
        model.step_changes_ = None if changes is None else np.array(changes, dtype=float)
        if model.step_changes_ is not None and model.step_changes_.shape != (len(model.variance_distances_), 2):
            raise ConfigError(
                f"step_changes has shape {list(model.step_changes_.shape)} for"
                f" {len(model.variance_distances_)} variance_distances (want one along and one across each)"
            )
        model.position_scale_ = float(description.get("position_scale", 1.0))
        model.position_dof_ = float(description.get("position_dof", np.inf))  # Gaussians before it
        model.position_scale_exponent_ = float(description.get("position_scale_exponent", 0.0))  # one scale before it
        model.goals_ = list(description["goals"])
        model.goal_xy_ = {g: np.array(v) for g, v in description["goal_xy"].items()}
        model.mean_step_ = {g: float(v) for g, v in description["mean_step"].items()}
        model.gps_ = {}
        for i, goal in enumerate(model.goals_):
            gps = []
            for k in range(2):
                theta = data[f"g{i}_{k}_theta"]
                lengthscale, signal, noise = np.exp(theta[:-2]), np.exp(theta[-2]), np.exp(theta[-1])
                gp = ExactGP(lengthscale=lengthscale, signal_variance=signal, noise_variance=noise, optimize=False)
                gps.append(gp.fit(data[f"g{i}_{k}_X"], data[f"g{i}_{k}_y"]))
            model.gps_[goal] = tuple(gps)
        model.pauses_ = PauseModel.from_arrays(data, model.goals_)  # None in folders from before it
        return model


def _scales_by_distance(distances: np.ndarray, squares: np.ndarray, groups: int = VARIANCE_DISTANCE_GROUPS):
    """(median distance, mean square of z) of ``groups`` equal groups of steps by distance from the goal.

    ``squares`` (N, 2) are the steps' z**2 per axis, ``distances`` (N,) their distances.
    """
    order = np.argsort(distances, kind="stable")
    parts = np.array_split(order, min(groups, len(order)))
    centres = np.array([np.median(distances[part]) for part in parts])
    scales = np.array([np.mean(squares[part]) for part in parts])
    return centres, scales


def _distance_group(distances: np.ndarray, query: np.ndarray, groups: int = VARIANCE_DISTANCE_GROUPS) -> np.ndarray:
    """The group of :func:`_scales_by_distance` (of ``distances``) that each ``query`` distance falls in."""
    parts = np.array_split(np.sort(distances), min(groups, len(distances)))
    upper = np.array([part[-1] for part in parts[:-1]])
    return np.searchsorted(upper, query, side="left")


def _step_changes(xy: np.ndarray, steps: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """(M, 3) of a walk's walking points ``xy`` (n, 2) and their ``steps`` (n, 2) (:func:`walk_steps`): for
    each pair of consecutive steps (the second taken from where the first ends; a pause between them
    breaks the pair), the distance from the goal (``distances`` (n,)) of the point between them, and
    the change from the first step to the second along the first's direction and across it (m)."""
    first, second = steps[:-1], steps[1:]
    consecutive = np.all(np.abs(xy[:-1] + first - xy[1:]) < 1e-9, axis=1)
    length = np.linalg.norm(first, axis=1)
    keep = consecutive & (length > 0)
    direction = first[keep] / length[keep, None]
    change = second[keep] - first[keep]
    along = np.sum(change * direction, axis=1)
    across = direction[:, 0] * change[:, 1] - direction[:, 1] * change[:, 0]
    return np.column_stack([distances[1:][keep], along, across])


def _step_changes_by_distance(changes: np.ndarray, distances: np.ndarray, least: int = 20) -> np.ndarray:
    """(groups, 2) root mean square change along and across (:func:`_step_changes` rows ``changes``) per
    distance group of :func:`_scales_by_distance` (of ``distances``); all pairs' for a group of fewer
    than ``least``."""
    groups = min(VARIANCE_DISTANCE_GROUPS, len(distances))
    group = _distance_group(distances, changes[:, 0], groups)
    overall = np.sqrt(np.mean(changes[:, 1:] ** 2, axis=0))
    result = np.tile(overall, (groups, 1))
    for g in range(groups):
        mine = changes[group == g, 1:]
        if len(mine) >= least:
            result[g] = np.sqrt(np.mean(mine**2, axis=0))
    return result


def _correlations_by_distance(sums, group, groups: int, lead: int, overall: float, least: int = 20) -> np.ndarray:
    """rho per distance group (``groups``,) from the sums of ``lead`` standardised deviations of the windows
    that start in it (``group`` (N,)), as ``step_correlation_`` is from all; ``overall`` where a group has
    fewer than ``least`` windows."""
    rhos = np.full(groups, float(overall))
    for g in range(groups):
        mine = sums[group == g]
        if len(mine) >= least:
            rhos[g] = _ar1_correlation_for_sum_variance(float(np.mean(mine**2)), lead)
    return rhos


def _ar1_correlation_for_sum_variance(variance: float, lead: int, largest: float = 0.95) -> float:
    """rho in [0, largest] with Var(z_1 + ... + z_lead) = variance for a unit AR(1) process."""

    def sum_variance(rho):
        return lead + 2 * sum((lead - lag) * rho**lag for lag in range(1, lead))

    if variance <= sum_variance(0.0):
        return 0.0
    if variance >= sum_variance(largest):
        return largest
    low, high = 0.0, largest
    for _ in range(60):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if sum_variance(middle) < variance else (low, middle)
    return 0.5 * (low + high)
