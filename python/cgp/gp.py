"""Gaussian process from "before" to "after" features (paper sections 3.4 and 3.5.1; C: the gp section of
cgp.h, which documents the model, the bounds and the optimiser in full)."""

from __future__ import annotations

import numpy as np

from . import _cgp
from ._arrays import number
from .errors import InvalidArgumentError, StateError

_MEANS = {"zero": 0, "identity": 1}
# cgp_gp_opts.kernel (CGP_GP_KERNEL_SE, CGP_GP_KERNEL_MATERN52 in cgp.h)
_KERNELS = {"se": 0, "matern52": 1}


def _kernel_code(kernel) -> int:
    if not isinstance(kernel, str) or kernel not in _KERNELS:
        raise InvalidArgumentError(f"kernel must be one of {', '.join(repr(k) for k in _KERNELS)}, got {kernel!r}")
    return _KERNELS[kernel]


_number = number


class GaussianProcess:
    """Multi-output GP regression with the squared-exponential kernel of Eq. 2 (or the Matérn 5/2 kernel).

    ``k(a, b) = theta2 * exp(-|a - b|^2 / (2 theta1^2))`` (with ``ard=True`` one length-scale per input
    dimension), noise variance ``noise`` (sigma^2), all output columns sharing the hyper-parameters.
    With ``kernel="matern52"``, ``k(a, b) = theta2 (1 + sqrt5 r + 5/3 r^2) exp(-sqrt5 r)`` with the same scaled
    distance r (``r^2 = sum_j (a_j - b_j)^2 / l_j^2``), the same theta and the same bounds.

    Parameters
    ----------
    noise : sigma^2 / L^2, the noise variance relative to the length scale L (default 2.5e-6: 0.01 mm^2, the
        paper's, on a face of L = 63 mm); the start value when ``learn_noise``. The fitted sigma^2 in data units
        is the fitted model's ``gp.noise``.
    length_scale : L, the data's length unit. None (default): taken from the training inputs (the RMS distance
        of the rows of S from their mean); ``EditSession`` passes the face size of its region model. The fit
        runs on S / L and T / L, so scaling the data by s scales every length output by s (unit-free).
    mean : ``"identity"`` (default: regress the edit T - S and add S back; needs D' == D) or ``"zero"``
        (the paper: regress T directly).
    ard : one length-scale per input dimension.
    learn_noise : also fit sigma^2 (it is then the last entry of ``theta``).
    n_starts : starting length-scales for the fit, multiples 1, 2, 0.5, 4, ... of the median pairwise
        distance m of the training inputs (default 3); the best likelihood is kept.
    min_lengthscale_rel : lower bound of the length-scale(s) in units of m (default 0.5; 0 gives the
        paper's unregularised maximum likelihood). With ~12 edited frames plain maximum likelihood drives the
        length-scale to ~0, which reduces the model to a constant edit.
    max_jitter : largest diagonal jitter, relative to mean(diag K), tried when K + sigma^2 I is not
        numerically positive definite (default 1e-6; 0 disables it).
    threads : threads for predict / neg_log_prob (0 = all cores); results do not depend on it.
    kernel : ``"se"`` (default: the squared exponential, the paper's Eq. 2) or ``"matern52"`` (Matérn 5/2: a
        less smooth prior, twice differentiable, which interpolates functions with sharp onsets, e.g. a
        smoothstep of one input, far better than the SE from ~20 samples). Saved with the model.

    The optimiser is libcgp's own L-BFGS (lbfgs.c) over log(theta) with analytic gradients and box bounds: a short run (5
    evaluations; on 128 evenly spaced frames when N > 128) from each start, then the best is polished on all
    the data to convergence (at most ``max_iter`` evaluations). Fitting goes through OpenBLAS, whose thread
    pool is slower than one thread for small N on a busy machine: ``threadpoolctl.threadpool_limits(1)`` or
    OPENBLAS_NUM_THREADS=1 help there.

    Threads: predict, neg_log_prob and the properties read a fitted C handle (const in cgp.h) and may be
    called from many threads at once. `fit` builds a new C handle and swaps it in when done, so a concurrent
    predict sees the previous fit or the new one, never a half-fitted one; two concurrent fits of the same
    object keep whichever ends last.
    """

    def __init__(self, noise: float | None = None, mean: str = "identity", ard: bool = False, *,
                 learn_noise: bool = False, n_starts: int = 3, min_lengthscale_rel: float = 0.5,
                 max_jitter: float = 1e-6, threads: int = 0, length_scale: float | None = None,
                 kernel: str = "se"):
        self._kernel_code = _kernel_code(kernel)
        if mean not in _MEANS:
            raise InvalidArgumentError(f"mean must be 'identity' or 'zero', got {mean!r}")
        for flag, nm in ((ard, "ard"), (learn_noise, "learn_noise")):
            if not isinstance(flag, (bool, np.bool_)):
                raise TypeError(f"{nm} must be a bool, got {type(flag).__name__}")
        if noise is None:
            noise = _cgp.GP.default_noise
        self._noise = _number(noise, "noise", minimum=0, strict=bool(learn_noise))
        self.length_scale_option = 0.0 if length_scale is None else _number(length_scale, "length_scale", minimum=0,
                                                                            strict=True)
        self.mean = mean
        self.ard = bool(ard)
        self.learn_noise = bool(learn_noise)
        self.n_starts = _number(n_starts, "n_starts", minimum=1, integer=True)
        self.min_lengthscale_rel = _number(min_lengthscale_rel, "min_lengthscale_rel", minimum=0)
        self.max_jitter = _number(max_jitter, "max_jitter", minimum=0)
        self.threads = _number(threads, "threads", minimum=0, integer=True)
        self._gp = None

    @classmethod
    def _from_handle(cls, h) -> "GaussianProcess":
        """The GaussianProcess of a fitted C handle (e.g. a loaded style's, copied by cgp_gp_copy), with the
        options it was made with (cgp_gp_get_opts): the same object a fit gives."""
        o = h.options
        mean = {v: k for k, v in _MEANS.items()}[o["mean"]]
        kernel = {v: k for k, v in _KERNELS.items()}[o["kernel"]]
        gp = cls(noise=o["noise"], mean=mean, ard=o["ard"], learn_noise=o["learn_noise"], n_starts=o["n_starts"],
                 min_lengthscale_rel=o["min_lengthscale_rel"], max_jitter=o["max_jitter"],
                 length_scale=o["length_scale"] or None, kernel=kernel)
        gp._gp = h
        return gp

    def copy(self) -> "GaussianProcess":
        """An independent GaussianProcess with the same options and fit (cgp_gp_copy when fitted), e.g. of a
        style's read-only view to refit."""
        gp = GaussianProcess._from_handle(self._gp.copy()) if self._gp is not None else None
        if gp is None:
            gp = GaussianProcess(self._noise, self.mean, self.ard, learn_noise=self.learn_noise,
                                 n_starts=self.n_starts, min_lengthscale_rel=self.min_lengthscale_rel,
                                 max_jitter=self.max_jitter, length_scale=self.length_scale_option or None,
                                 kernel=self.kernel)
        gp.threads = self.threads
        return gp

    @property
    def kernel(self) -> str:
        """The covariance function: ``"se"`` (Eq. 2) or ``"matern52"`` (cgp_gp_opts.kernel; a loaded style's
        GP reports the one it was fitted with)."""
        return {v: k for k, v in _KERNELS.items()}[self._kernel_code]

    @property
    def is_view(self) -> bool:
        """True for a style's GP (StyleModel.gp): a read-only view of the C style's own, borrowed, not copied."""
        return self._gp is not None and bool(self._gp.is_view)

    def _handle(self, max_iter: int):
        return _cgp.GP(self._noise, _MEANS[self.mean], self.ard, self.learn_noise, max_iter, self.n_starts,
                       self.min_lengthscale_rel, self.max_jitter, self.length_scale_option, self._kernel_code)

    def _fitted(self):
        if self._gp is None:
            raise StateError("the GaussianProcess is not fitted: call fit(S, T) first")
        return self._gp

    # ------------------------------------------------------------------ fitting

    def fit(self, S, T, theta=None, optimize: bool = True, max_iter: int = 100, progress=None) -> "GaussianProcess":
        """Fit to before features S (N, D) and after features T (N, D').

        theta: None, or the hyper-parameters (see ``theta``) to use as they are (``optimize=False``) or to
        start a single optimisation from (``optimize=True``). max_iter: likelihood evaluations per start.
        progress: None, or a callable taking the share of the likelihood-evaluation budget used, called after
        each evaluation and with 1 at the end (cgp_gp_set_progress); a true return raises
        cgp.errors.CancelledError, an exception it raises propagates.
        Returns self. A failed or cancelled fit leaves a previous fit in place."""
        if not isinstance(optimize, (bool, np.bool_)):
            raise TypeError(f"optimize must be a bool, got {type(optimize).__name__}")
        max_iter = _number(max_iter, "max_iter", minimum=1, integer=True)
        if theta is None and not optimize:
            raise InvalidArgumentError("theta must be given when optimize=False")
        if self._gp is not None and self._gp.is_view:
            raise StateError("fit: this GaussianProcess is a read-only view of a style's GP (StyleModel.gp); "
                             "fit a new cgp.GaussianProcess, or a copy()")
        h = self._handle(max_iter)
        h.fit(S, T, theta, bool(optimize), progress)
        self._gp = h
        return self

    @property
    def theta(self) -> np.ndarray:
        """Fitted hyper-parameters (natural scale): the length-scale (D of them with ard), the magnitude
        theta2, then sigma^2 if learn_noise."""
        return self._fitted().theta

    @property
    def lengthscale(self):
        """theta1: a float, or an array (D,) with ard."""
        ls = self._fitted().lengthscales  # cgp_gp_lengthscales: C decodes theta
        return ls if self.ard else float(ls[0])

    @property
    def magnitude(self) -> float:
        """theta2, the kernel's magnitude (prior variance of each output)."""
        return float(self._fitted().magnitude)

    @property
    def noise(self) -> float:
        """sigma^2 of the fit in data units (learnt, or the relative noise given times L^2); before a fit, the
        relative noise given."""
        return float(self._gp.noise) if self._gp is not None else self._noise

    @property
    def length_scale(self) -> float:
        """L, the length scale the fit used (the one given, or taken from the training inputs)."""
        return float(self._fitted().length_scale)

    @property
    def jitter(self) -> float:
        """Diagonal jitter added to K + sigma^2 I at the fit (0 unless it was badly conditioned)."""
        return float(self._fitted().jitter)

    @property
    def n_train(self) -> int:
        return int(self._fitted().n)

    @property
    def X_train(self) -> np.ndarray:
        """The training inputs S (N, D) (a copy)."""
        return self._fitted().train_inputs

    def loo_residuals(self) -> np.ndarray:
        """Leave-one-out residuals (N, D') of the training targets at the fitted theta and noise, in closed form
        (Rasmussen & Williams 2006, Eq. 5.12; cgp_gp_loo_residuals): row i is the regressed target of pair i
        minus its prediction from the other N - 1."""
        return self._fitted().loo_residuals()

    def mean_edit(self) -> np.ndarray:
        """The mean edit of the training pairs, mean_i (T_i - S_i) (D,) (cgp_gp_mean_edit; needs D' == D)."""
        return self._fitted().mean_edit()

    def neg_log_marginal_likelihood(self, theta=None, eval_gradient: bool = False):
        """Eq. 1 summed over the output columns, at theta (default: the fitted one):
        D'/2 log|K + sigma^2 I| + 1/2 tr(Y^T (K + sigma^2 I)^-1 Y) + N D'/2 log 2 pi, Y = T - mean(S).
        With eval_gradient, returns (value, d value / d log theta)."""
        return self._fitted().nlml(theta, bool(eval_gradient))

    # ------------------------------------------------------------------ prediction

    def predict(self, X):
        """Eq. 3: mean U and latent variance V (without sigma^2, as scikit-learn's return_std**2).

        X (M, D), or one frame (D,) taken as M = 1, gives U (M, D') and V (M,)."""
        return self._fitted().predict(X, self.threads)

    def neg_log_prob(self, Y, X, return_grad: bool = False):
        """L_S(y|x) of Eq. 3, |y - U(x)|^2 / (2 V(x)) + (D'/2) log V(x), row by row: shape (M,) (1-D Y and X
        are one frame). With return_grad also dL_S/dy = (y - U(x)) / V(x), shape (M, D')."""
        return self._fitted().neg_log_prob(Y, X, bool(return_grad), self.threads)

    def __repr__(self) -> str:
        state = f"fitted on {self.n_train} frames, theta={np.array2string(self.theta, precision=4)}" \
            if self._gp is not None else "unfitted"
        kernel = f", kernel={self.kernel!r}" if self.kernel != "se" else ""
        return f"GaussianProcess(noise={self._noise}, mean={self.mean!r}, ard={self.ard}{kernel}; {state})"


def kernel_matrix(A, B, lengthscales, magnitude: float = 1.0, kernel: str = "se") -> np.ndarray:
    """The Eq. 2 kernel (m, n) between the rows of A (m, d) and B (n, d), computed in C (cgp_gp_kernel_matrix_ex,
    the GP's own exp): `lengthscales` one value (isotropic) or d (ARD), e.g. a fitted GP's `lengthscale` and
    `magnitude`; `kernel` as GaussianProcess's (``"se"`` or ``"matern52"``, e.g. a fitted GP's `kernel`)."""
    code = _kernel_code(kernel)
    ell = np.atleast_1d(np.asarray(lengthscales, dtype=np.float64))
    return _cgp.gp_kernel_matrix(A, B, ell, float(magnitude), code)


def median_distance(X) -> float:
    """The median Euclidean distance between the rows of X (n, d), computed in C (cgp_gp_median_distance: the
    unit cgp_gp_fit starts its length-scale search from); 1.0 when n < 2 or all rows coincide."""
    return float(_cgp.gp_median_distance(np.ascontiguousarray(X, dtype=np.float64)))
