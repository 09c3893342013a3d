"""ExactGP against scikit-learn's GaussianProcessRegressor(C * RBF(ARD) + WhiteKernel)."""

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from fallplan.errors import FallplanError
from fallplan.prediction import ExactGP


def data(n=120, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform([3.5, 2.0], [6.3, 6.5], size=(n, 2))
    y = 0.3 * np.sin(1.3 * X[:, 0]) * np.cos(0.7 * X[:, 1]) + 0.02 * rng.normal(size=n)
    return X, y


def sklearn_model(lengthscale, signal, noise, optimizer=None):
    kernel = ConstantKernel(signal, (1e-6, 1e3)) * RBF(lengthscale, (0.05, 50.0)) + WhiteKernel(noise, (1e-6, 1e1))
    return GaussianProcessRegressor(kernel, alpha=0.0, optimizer=optimizer, normalize_y=False)


def sklearn_theta(theta):
    """Our log([l..., sf2, sn2]) in scikit-learn's order log([sf2, l..., sn2])."""
    return np.concatenate([[theta[-2]], theta[:-2], [theta[-1]]])


def test_same_log_marginal_likelihood_at_the_same_hyperparameters():
    X, y = data()
    ours = ExactGP(lengthscale=[0.8, 1.3], signal_variance=0.05, noise_variance=1e-3, optimize=False).fit(X, y)
    theirs = sklearn_model([0.8, 1.3], 0.05, 1e-3).fit(X, y)
    rng = np.random.default_rng(1)
    for theta in [ours.theta_] + [np.log(rng.uniform([0.2, 0.2, 0.01, 1e-4], [3, 3, 1, 1e-2])) for _ in range(5)]:
        value = ours.log_marginal_likelihood(theta)
        reference = theirs.log_marginal_likelihood(sklearn_theta(theta))
        assert value == pytest.approx(reference, rel=1e-9)


def test_gradient_matches_finite_differences():
    X, y = data(60)
    gp = ExactGP(lengthscale=[0.7, 1.1], signal_variance=0.1, noise_variance=1e-3, optimize=False).fit(X, y)
    _, gradient = gp.log_marginal_likelihood(gp.theta_, eval_gradient=True)
    h = 1e-6
    for j in range(len(gp.theta_)):
        step = np.zeros(len(gp.theta_))
        step[j] = h
        numeric = (gp.log_marginal_likelihood(gp.theta_ + step) - gp.log_marginal_likelihood(gp.theta_ - step)) / (
            2 * h
        )
        assert gradient[j] == pytest.approx(numeric, rel=1e-5, abs=1e-6)


def test_fit_is_at_least_as_good_as_scikit_learn_from_the_same_start():
    X, y = data(150, seed=3)
    start = dict(lengthscale=[1.0, 1.0], signal_variance=0.1, noise_variance=1e-2)
    ours = ExactGP(**start, n_restarts=0).fit(X, y)
    theirs = sklearn_model([1.0, 1.0], 0.1, 1e-2, optimizer="fmin_l_bfgs_b").fit(X, y)
    assert ours.log_marginal_likelihood_value_ >= theirs.log_marginal_likelihood_value_ - 1e-6
    assert ours is ours.fit(X, y)  # fit returns self


def test_same_predictions_as_scikit_learn():
    X, y = data()
    ours = ExactGP(lengthscale=[0.8, 1.3], signal_variance=0.05, noise_variance=1e-3, optimize=False).fit(X, y)
    theirs = sklearn_model([0.8, 1.3], 0.05, 1e-3).fit(X, y)
    X_test = data(300, seed=9)[0]
    mean, std = ours.predict(X_test, return_std=True, include_noise=True)
    reference_mean, reference_std = theirs.predict(X_test, return_std=True)  # WhiteKernel: noise included
    np.testing.assert_allclose(mean, reference_mean, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(std, reference_std, rtol=1e-6, atol=1e-9)
    latent_mean, latent_std = ours.predict(X_test, return_std=True)
    np.testing.assert_allclose(latent_mean, mean)
    assert np.all(latent_std < std)


def test_fitted_attributes_and_bounds():
    X, y = data(100, seed=4)
    gp = ExactGP(random_state=0, n_restarts=2).fit(X, y)
    assert gp.lengthscale_.shape == (2,)
    assert np.all((gp.lengthscale_ >= 0.05 - 1e-12) & (gp.lengthscale_ <= 50 + 1e-9))
    assert gp.noise_variance_ >= 1e-6 - 1e-15
    assert gp.log_marginal_likelihood() == pytest.approx(gp.log_marginal_likelihood_value_)
    again = ExactGP(random_state=0, n_restarts=2).fit(X, y)
    np.testing.assert_array_equal(gp.theta_, again.theta_)


def test_jitter_rescues_duplicate_inputs():
    X = np.repeat(np.array([[4.0, 3.0], [5.0, 4.0]]), 5, axis=0)
    y = np.repeat([0.1, -0.2], 5)
    gp = ExactGP(
        lengthscale=1.0, signal_variance=1.0, noise_variance=1e-12, optimize=False, noise_variance_bounds=(1e-14, 1.0)
    ).fit(X, y)
    assert np.all(np.isfinite(gp.predict(X)))


def test_errors():
    with pytest.raises(FallplanError, match="not fitted"):
        ExactGP().predict(np.zeros((1, 2)))
    with pytest.raises(FallplanError, match="finite"):
        ExactGP().fit(np.array([[np.nan, 1.0]]), np.array([1.0]))
    with pytest.raises(FallplanError, match="> 0"):
        ExactGP(lengthscale=-1.0).fit(np.zeros((2, 1)), np.zeros(2))


def test_single_threaded_blas_restores_thread_counts():
    from fallplan.prediction import blas_threads

    libraries = blas_threads._loaded_openblas()
    before = [get() for get, _ in libraries]
    with blas_threads.single_threaded_blas():
        assert all(get() == 1 for get, _ in libraries)
    assert [get() for get, _ in libraries] == before


def test_scikit_learn_clone_and_parameters():
    from sklearn.base import clone

    X, y = data(60, seed=5)
    gp = ExactGP(lengthscale=[0.7, 1.1], n_restarts=1, random_state=3)
    copy = clone(gp)
    assert copy is not gp and copy.get_params() == gp.get_params()
    assert not hasattr(copy, "alpha_")
    fitted = gp.fit(X, y)
    np.testing.assert_array_equal(clone(fitted).fit(X, y).theta_, fitted.theta_)  # same random_state, same fit
    assert gp.set_params(n_restarts=0) is gp and gp.n_restarts == 0
    with pytest.raises(FallplanError, match="no parameter 'seed'"):
        gp.set_params(seed=1)
    assert "random_state=3" in repr(gp)


def test_predict_checks_the_number_of_features():
    X, y = data(40)
    gp = ExactGP(optimize=False).fit(X, y)
    assert gp.n_features_in_ == 2
    with pytest.raises(FallplanError, match="n_features_in_ = 2"):
        gp.predict(np.zeros((3, 3)))
    with pytest.raises(FallplanError, match="n_features_in_ = 2"):
        gp.predict(np.zeros(2))
