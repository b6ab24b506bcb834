"""Pedestrian dead reckoning: steps and headings from a synthetic walk, the alignment to the
building frame, and the HMM transitions that follow a walked displacement."""
import numpy as np

from h4lo.fingerprint.hmm import displacement_kernel
from h4lo.fingerprint.model import RadioMap
from h4lo.pdr import GRAVITY, detect_steps, displacements, fit_alignment


def test_steps_and_heading_of_a_walk_with_the_phone_turned_left():
    rate, seconds, cadence = 100.0, 10.0, 1.8
    t = np.arange(0, seconds, 1 / rate)
    acc = np.zeros((len(t), 3))
    acc[:, 2] = GRAVITY + 2.0 * np.sin(2 * np.pi * cadence * t)     # one bounce a step
    half = np.pi / 4                                                   # 90 degrees about z: top edge (+y) to -x
    quat = np.tile([np.cos(half), 0.0, 0.0, np.sin(half)], (len(t), 1))
    steps = detect_steps(t, acc, quat)
    assert abs(len(steps) - cadence * seconds) <= 1
    np.testing.assert_allclose(np.abs(steps.heading), np.pi, atol=1e-6)
    d = displacements(steps, np.array([0.0, 5.0]), np.array([5.0, seconds]))
    assert (d[:, 0] < 0).all() and np.allclose(d[:, 1], 0, atol=1e-6)
    np.testing.assert_allclose(d.sum(axis=0)[0], -steps.length.sum())


def test_alignment_recovers_rotation_and_scale_despite_turns():
    rng = np.random.default_rng(3)
    pdr = rng.normal(0, 5, (60, 2))
    c = 0.65 * np.exp(0.7j)
    z = c * (pdr[:, 0] + 1j * pdr[:, 1])
    true = np.column_stack([z.real, z.imag]) + rng.normal(0, 0.1, (60, 2))
    true[:5] = rng.normal(0, 5, (5, 2))                      # legs where the walker turned off the line
    al = fit_alignment(pdr, true)
    assert abs(al.rotation - 0.7) < 0.02 and abs(al.scale - 0.65) < 0.02 and al.n <= 57
    np.testing.assert_allclose(al.apply(pdr[10:12]), true[10:12], atol=0.5)


def test_displacement_kernel_moves_the_mass_by_the_walked_vector():
    S = 12
    centres = np.column_stack([np.arange(S, dtype=float), np.zeros(S)])
    rm = RadioMap(["a"], centres, np.zeros(S, int), np.empty((0, 2), int), np.zeros((S, 1)), np.ones((S, 1)),
                  np.ones((S, 1)), np.ones(S))
    K = displacement_kernel(rm, np.array([3.0, 0.0]), 0.8).toarray()
    np.testing.assert_allclose(K.sum(axis=1), 1.0)
    assert (np.argmax(K[:S - 3], axis=1) == np.arange(3, S)).all()
    assert np.argmax(K[S - 1]) == S - 1                      # walked into the wall: stays at the end
