"""Smoothing of the mirror's commands: ``auto``, ``none``, ``ema`` and ``one-euro``.

Each filter takes one actuator vector per frame with the frame's time (seconds on the loop's clock),
so the same filter behaves alike at 15 and at 60 fps, and :meth:`Smoother.reset` forgets the past
(the face was lost and the head eased to neutral: the next face starts afresh).

Hostile input never poisons a filter's state (one NaN there would freeze the head for the rest of
the session): a time that is not finite or goes backwards starts the filter afresh at this frame,
and an actuator whose value (or filtered state) is not finite has no past, so its next finite value
is taken as it is.

``ema``
    exponential moving average with time constant ``tau``: ``alpha = 1 - exp(-dt / tau)``.
``auto`` (the default)
    ``none`` for a source whose values its own tracker has filtered already (a blendshape source:
    :attr:`faceapp.live.au_route.AuRoute.prefiltered`), ``one-euro`` for everything else.  ARKit
    smooths its blendshapes on the phone: in ``livelinkface_rom_4.csv`` the median frame-to-frame
    second difference is 0.0004-0.001 of a shape's 5-95 % range (JawOpen, BrowInnerUp,
    EyeBlinkLeft), against 0.004-0.03 for the AUs of the OpenFace file (AU45, AU25, AU26), which are
    estimated frame by frame.  A second low-pass on top only adds lag, which the robot's own
    response (the slew limit and its servos) already has plenty of: on that file the one-euro
    filter cost the mouth 0.016-0.017 of its correlation (docs/MIRROR.md, the ARKit paragraph).
``one-euro``
    the 1-euro filter (Casiez, Roussel & Vogel, "1 Euro Filter: A Simple Speed-based Low-pass Filter
    for Noisy Input in Interactive Systems", CHI 2012): an EMA whose cutoff frequency rises with the
    (itself low-passed) speed, ``fc = min_cutoff + beta * |dx/dt|``, so a still face is steady (the
    cutoff stays at ``min_cutoff``) and a fast one does not lag.  Defaults for actuator values on
    0-255 at 15-30 fps: ``min_cutoff`` 1.5 Hz (a held expression wobbles less than a unit), ``beta``
    0.01 per unit/s (a full-range move over 0.2 s, ~1300 units/s, opens the cutoff to ~14 Hz, a lag
    of about 10 ms), ``d_cutoff`` 1 Hz for the speed estimate, as in the paper.
"""
from __future__ import annotations

import math

import numpy as np


class Smoother:
    """Interface: ``__call__(values, t) -> values``; ``reset()``."""

    name = "none"

    def __call__(self, values: np.ndarray, t: float) -> np.ndarray:
        return np.asarray(values, dtype=float)

    def reset(self) -> None:
        pass


class Ema(Smoother):
    name = "ema"

    def __init__(self, tau: float = 0.1):
        if not tau > 0:
            raise ValueError("ema: tau must be > 0")
        self.tau = float(tau)
        self.reset()

    def reset(self) -> None:
        self._y: np.ndarray | None = None
        self._t = 0.0

    def __call__(self, values: np.ndarray, t: float) -> np.ndarray:
        x = np.asarray(values, dtype=float)
        t = float(t)
        if not math.isfinite(t):
            self.reset()
            return x.copy()
        if self._y is None or t < self._t:
            self._y, self._t = x.copy(), t
            return x.copy()
        alpha = 1.0 - math.exp(-(t - self._t) / self.tau)
        with np.errstate(invalid="ignore", over="ignore"):
            self._y = _fresh_where_bad(self._y + alpha * (x - self._y), x)
        self._t = t
        return self._y.copy()


def _fresh_where_bad(state: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``state``, with ``x`` (the frame's own value) where ``state`` is not finite: an actuator
    without a usable past starts afresh instead of carrying NaN on."""
    return np.where(np.isfinite(state), state, x)


def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
    """Smoothing factor of a first-order low-pass at ``cutoff`` Hz for a step of ``dt`` s."""
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff))
    return 1.0 / (1.0 + tau / dt)


class OneEuro(Smoother):
    name = "one-euro"

    def __init__(self, min_cutoff: float = 1.5, beta: float = 0.01, d_cutoff: float = 1.0):
        if not (min_cutoff > 0 and d_cutoff > 0 and beta >= 0):
            raise ValueError("one-euro: min_cutoff and d_cutoff must be > 0, beta >= 0")
        self.min_cutoff, self.beta, self.d_cutoff = float(min_cutoff), float(beta), float(d_cutoff)
        self.reset()

    def reset(self) -> None:
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t = 0.0

    def __call__(self, values: np.ndarray, t: float) -> np.ndarray:
        x = np.asarray(values, dtype=float)
        t = float(t)
        if not math.isfinite(t):
            self.reset()
            return x.copy()
        if self._x is None or t < self._t:
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), t
            return x.copy()
        dt = t - self._t
        if dt == 0:                       # the same instant again: nothing new to filter
            self._x = _fresh_where_bad(self._x, x)
            return self._x.copy()
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            dx = (x - self._x) / dt
            d = self._dx + _alpha(self.d_cutoff, dt) * (dx - self._dx)
            cutoff = self.min_cutoff + self.beta * np.abs(d)
            y = self._x + _alpha(cutoff, dt) * (x - self._x)
        bad = ~(np.isfinite(y) & np.isfinite(d))
        self._x = np.where(bad, x, y)
        self._dx = np.where(bad, 0.0, d)
        self._t = t
        return self._x.copy()


SMOOTHERS = ("auto", "none", "ema", "one-euro")


def resolve_smoothing(name: str, prefiltered: bool = False) -> str:
    """The smoothing ``auto`` stands for (see the module docstring); any other name as it is."""
    if name == "auto":
        return "none" if prefiltered else "one-euro"
    return name


def make_smoother(name: str, ema_tau: float = 0.1, min_cutoff: float = 1.5, beta: float = 0.01,
                  d_cutoff: float = 1.0, prefiltered: bool = False) -> Smoother:
    """The smoother called ``name``; ``prefiltered`` says the source's values are filtered already
    (what ``auto`` goes by).  ``auto``'s smoother is named ``auto: <what it chose>``."""
    if name == "auto":
        smoother = make_smoother(resolve_smoothing(name, prefiltered), ema_tau, min_cutoff, beta, d_cutoff)
        smoother.name = f"auto: {smoother.name}"
        return smoother
    if name == "none":
        return Smoother()
    if name == "ema":
        return Ema(ema_tau)
    if name == "one-euro":
        return OneEuro(min_cutoff, beta, d_cutoff)
    raise ValueError(f"unknown smoothing {name!r}; known: {', '.join(SMOOTHERS)}")
