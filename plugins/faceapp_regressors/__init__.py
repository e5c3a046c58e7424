"""Built-in regressors: scikit-learn pipelines from a feature vector to every learned actuator.

Each kind's ``build(pca=None, seed=0)`` returns an unfitted multi-output estimator:

    features -> StandardScaler -> [PCA(pca)] -> model        (targets standardised where the model needs it)

``linear``  ordinary least squares, the paper's LR.
``ridge``   L2-regularised least squares; the penalty is chosen by efficient leave-one-out CV
            (``RidgeCV``) over ``RIDGE_ALPHAS``.
``svr``     RBF support-vector regression, one SVR per actuator, on standardised targets.
``mlp``     a multilayer perceptron whose hyperparameters are searched with ``GridSearchCV``, as
            Auflem et al. (2022) did, over ``MLP_GRID`` (see there: hidden layer sizes, activation,
            L2 penalty ``alpha``, ``learning_rate_init``; 3-fold CV on the training set only).
``gp``      a non-linear model: a Gaussian process with an RBF kernel plus a noise term, its
            hyperparameters fitted by maximising the marginal likelihood of the training set (no
            test data, no grid).  With ``pca`` the components are whitened and each gets its own
            length scale (ARD), so components that carry only noise are switched off by the fit.
            Faces respond smoothly but non-linearly to actuators (saturation, couplings).  Measured
            on a 500-pose simulated-head dataset with dlib68 distances: GP (PCA 30) 21.8, ridge
            21.5, PCA27 + LR 24.1 mean test RMSE: the landmark error, not the model, is the limit
            there, which is why ``faceapp evaluate``'s own configuration changes the features
            (appearance, :mod:`faceapp.learn.training`) and keeps ``ridge``.
``mean``    predicts the training mean of each actuator: the floor every model must clear.

Targets are standardised with ``TransformedTargetRegressor`` for models that are not scale-free
(SVR, MLP; the GP normalises its own), so one set of hyperparameters fits actuators of any range.

Only stock scikit-learn classes are used, so a fitted pipeline saves with ``skops.io`` and loads
again without trusting any project code (:mod:`faceapp.learn.modelfile`); the few that skops does
not trust by default are declared per kind (``skops_types``: the MLP's optimiser state, the GP's
kernels), which puts them on the model file's allow-list.  scikit-learn is imported when a
model is built, not when the plugin loads, so commands that train nothing start fast.
"""
from __future__ import annotations

from typing import Any

import numpy as np

import faceapp
from faceapp.learn.regressor import RegressorKind

N_JOBS = 2
"""Parallel fits inside the grid searches (the target machine has two cores)."""

RIDGE_ALPHAS = tuple(float(a) for a in np.logspace(-3, 4, 15))

MLP_GRID: dict[str, list[Any]] = {
    "model__regressor__hidden_layer_sizes": [(64,), (128,), (64, 64)],
    "model__regressor__activation": ["relu", "tanh"],
    "model__regressor__alpha": [1e-4, 1e-2],
    "model__regressor__learning_rate_init": [1e-3, 1e-2],
}
"""The MLP grid: 3 x 2 x 2 x 2 = 24 candidates x 3 folds.  Auflem et al. tuned the same four
hyperparameters; the values are kept few so the whole ``faceapp evaluate`` stays within a minute on
two cores (Adam, at most ``MLP_MAX_ITER`` epochs, early stopping on a 10% validation split after
10 epochs without improvement)."""

MLP_MAX_ITER = 400

GP_LENGTH_SCALE = 3.0
"""Initial RBF length scale on whitened (unit-variance) inputs; the fit moves it within
``GP_LENGTH_BOUNDS``.  Below 1 (a unit-variance input) a kernel would fit noise, a local optimum the
lower bound rules out."""
GP_LENGTH_BOUNDS = (1.0, 1e3)
GP_NOISE = 1e-2
"""Initial noise level (the targets are normalised, so 1e-2 is 1% of their variance)."""


def _pipeline(model: Any, pca: int | None, whiten: bool = False) -> Any:
    from sklearn.decomposition import PCA
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    steps: list[tuple[str, Any]] = [("scale", StandardScaler())]
    if pca:
        steps.append(("pca", PCA(n_components=int(pca), whiten=whiten, svd_solver="full")))
    steps.append(("model", model))
    return Pipeline(steps)


def _scaled_targets(model: Any) -> Any:
    from sklearn.compose import TransformedTargetRegressor
    from sklearn.preprocessing import StandardScaler

    return TransformedTargetRegressor(regressor=model, transformer=StandardScaler())


def build_mean(pca: int | None = None, seed: int = 0) -> Any:
    from sklearn.dummy import DummyRegressor
    from sklearn.pipeline import Pipeline

    return Pipeline([("model", DummyRegressor(strategy="mean"))])


def build_linear(pca: int | None = None, seed: int = 0) -> Any:
    from sklearn.linear_model import LinearRegression

    return _pipeline(LinearRegression(), pca)


def build_ridge(pca: int | None = None, seed: int = 0) -> Any:
    from sklearn.linear_model import RidgeCV

    return _pipeline(RidgeCV(alphas=RIDGE_ALPHAS), pca)


def build_svr(pca: int | None = None, seed: int = 0) -> Any:
    from sklearn.multioutput import MultiOutputRegressor
    from sklearn.svm import SVR

    model = _scaled_targets(MultiOutputRegressor(SVR(kernel="rbf", C=3.0, epsilon=0.05, gamma="scale")))
    return _pipeline(model, pca)


def build_mlp(pca: int | None = None, seed: int = 0) -> Any:
    from sklearn.model_selection import GridSearchCV, KFold
    from sklearn.neural_network import MLPRegressor

    mlp = MLPRegressor(max_iter=MLP_MAX_ITER, early_stopping=True, validation_fraction=0.1,
                       n_iter_no_change=10, random_state=seed)
    pipe = _pipeline(_scaled_targets(mlp), pca)
    return GridSearchCV(pipe, MLP_GRID, cv=KFold(3, shuffle=True, random_state=seed),
                        scoring="neg_mean_squared_error", n_jobs=N_JOBS, refit=True)


def build_gp(pca: int | None = None, seed: int = 0) -> Any:
    """Gaussian process: constant x RBF + white noise, hyperparameters by marginal likelihood.

    With ``pca`` the components are whitened and the RBF gets one length scale per component (ARD),
    so the fit itself decides which components matter; without it the RBF is isotropic.
    """
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    length = np.full(int(pca), GP_LENGTH_SCALE) if pca else GP_LENGTH_SCALE
    kernel = (ConstantKernel(1.0, (1e-2, 1e2)) * RBF(length, GP_LENGTH_BOUNDS)
              + WhiteKernel(GP_NOISE, (1e-6, 1.0)))
    return _pipeline(GaussianProcessRegressor(kernel, normalize_y=True, random_state=seed), pca, whiten=True)


MLP_TYPES: tuple[str, ...] = (
    "sklearn.neural_network._stochastic_optimizers.AdamOptimizer",
    "sklearn.neural_network._stochastic_optimizers.SGDOptimizer",
)
"""The optimiser state a fitted ``MLPRegressor`` keeps."""

GP_TYPES: tuple[str, ...] = (
    "sklearn.gaussian_process.kernels.ConstantKernel",
    "sklearn.gaussian_process.kernels.Product",
    "sklearn.gaussian_process.kernels.RBF",
    "sklearn.gaussian_process.kernels.Sum",
    "sklearn.gaussian_process.kernels.WhiteKernel",
)
"""The kernel classes of :func:`build_gp` (fitted kernels keep the same classes)."""

KINDS = [
    RegressorKind("mean", "baseline: predicts each actuator's training mean", build_mean),
    RegressorKind("linear", "linear least squares (the paper's LR)", build_linear),
    RegressorKind("ridge", "ridge regression, penalty by leave-one-out CV", build_ridge),
    RegressorKind("svr", "RBF support-vector regression per actuator", build_svr),
    RegressorKind("mlp", "multilayer perceptron, grid search over layers, activation, alpha, "
                         "learning rate (Auflem et al.)", build_mlp, skops_types=MLP_TYPES),
    RegressorKind("gp", "Gaussian process (RBF with per-component length scales + noise), fitted by "
                        "marginal likelihood; give --pca for landmarks/distances", build_gp,
                   skops_types=GP_TYPES),
]


@faceapp.hookimpl
def faceapp_regressors() -> list[RegressorKind]:
    return list(KINDS)
