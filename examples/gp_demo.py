"""Learn an editing style from a few edited frames with cgp.GaussianProcess and apply it to a whole sequence.

A synthetic "performance" of 900 frames moves smoothly through a 27-dimensional feature space (a stand-in for
the region PCA+ICA features of the paper). The "animator's style" is a nonlinear edit of every frame
(exaggerate some features in proportion to how open the pose is, damp others). We show the GP 15 edited key
frames, predict the edit for every other frame, and compare with two baselines: leaving the frames unedited
and adding the average edit of the key frames. Runs in well under 10 s.
"""
import time

import numpy as np

import cgp

D, F, K = 27, 900, 15


def performance(rng):
    """A smooth trajectory: a few sinusoids per dimension, mixed."""
    t = np.linspace(0, 30, F)[:, None]
    freq = rng.uniform(0.1, 0.6, size=(1, 6))
    phase = rng.uniform(0, 2 * np.pi, size=(1, 6))
    base = np.sin(freq * t + phase)  # (F, 6) latent motion
    mix = rng.normal(size=(6, D)) / np.sqrt(6)
    return base @ mix + 0.02 * rng.normal(size=(F, D))


def style(S):
    """The animator's edit: more where the pose is 'open' (feature 0 high), a little damping elsewhere."""
    openness = 1 / (1 + np.exp(-3 * S[:, :1]))
    gain = np.linspace(0.6, -0.3, D)[None, :]
    return S + openness * gain * np.tanh(S) + 0.1 * np.sin(2 * S[:, 1:2])


def rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def main():
    rng = np.random.default_rng(2009)
    S_all = performance(rng)
    T_all = style(S_all)
    keys = np.linspace(0, F - 1, K).astype(int)  # the frames the animator edited
    held = np.setdiff1d(np.arange(F), keys)

    # medians of repeated calls (the first ones also start the BLAS and OpenMP thread pools)
    fit_times, pred_times = [], []
    for _ in range(7):
        t0 = time.perf_counter()
        gp = cgp.GaussianProcess(noise=1e-4).fit(S_all[keys], T_all[keys])
        fit_times.append(time.perf_counter() - t0)
    for _ in range(21):
        t0 = time.perf_counter()
        U, V = gp.predict(S_all)
        pred_times.append(time.perf_counter() - t0)
    t_fit, t_pred = float(np.median(fit_times)), float(np.median(pred_times))

    paper = cgp.GaussianProcess(noise=1e-4, mean="zero").fit(S_all[keys], T_all[keys])
    U0, _ = paper.predict(S_all)

    mean_edit = (T_all[keys] - S_all[keys]).mean(0)
    print(f"GP style transfer demo: {F} frames, D = {D} features, {K} edited key frames (libcgp {cgp.__version__})")
    print(f"  fitted theta (length-scale, magnitude): {np.array2string(gp.theta, precision=4)}")
    print(f"  fit {1e3 * t_fit:.2f} ms; predict all {F} frames {1e3 * t_pred:.2f} ms "
          f"({1e6 * t_pred / F:.2f} us per frame); medians of repeated calls")
    print("  held-out RMS error of the edited features (lower is better):")
    print(f"    unedited frames              {rms(S_all[held], T_all[held]):.4f}")
    print(f"    plus the mean key-frame edit {rms(S_all[held] + mean_edit, T_all[held]):.4f}")
    print(f"    GP, zero mean (the paper)    {rms(U0[held], T_all[held]):.4f}")
    print(f"    GP, identity mean (default)  {rms(U[held], T_all[held]):.4f}")
    far = np.full((1, D), 4.0)  # a pose unlike every key frame
    u_far, v_far = gp.predict(far)
    u0_far, _ = paper.predict(far)
    print(f"  a pose far from every key frame: variance V = {v_far[0]:.3g} (prior {gp.magnitude:.3g}); "
          f"identity mean keeps it within {rms(u_far, far):.3g} of itself, zero mean moves it "
          f"{rms(u0_far, far):.3g} (toward the average, the failure of the paper's Fig. 7)")
    Y = U[held[:5]] + 0.05
    print(f"  L_S(y|x) of a slightly perturbed prediction, 5 frames: "
          f"{np.array2string(gp.neg_log_prob(Y, S_all[held[:5]]), precision=2)}")


if __name__ == "__main__":
    main()
