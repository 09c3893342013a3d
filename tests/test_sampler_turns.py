"""Headings of predicted samples: the generator's heading rule, one source for walks and samples."""

import numpy as np

from fallplan.patient.activities import motion_headings, step_headings


def test_the_heading_rule_of_many_paths_is_the_walks_rule():
    """step_headings on (S, n, 2) steps gives each row what the generator's motion_headings gives its
    waypoints: a step of MIN_STEP_M or less keeps the heading."""
    rng = np.random.default_rng(1)
    paths = np.cumsum(rng.normal(0.0, 0.06, size=(30, 12, 2)), axis=1)
    initial = rng.uniform(-np.pi, np.pi, 30)
    many = step_headings(np.diff(paths, axis=1), initial)
    for row in range(30):
        np.testing.assert_array_equal(many[row], motion_headings(paths[row], initial[row])[:-1])
    assert np.mean(np.diff(many, axis=1) == 0) > 0.1  # short steps did keep the heading
