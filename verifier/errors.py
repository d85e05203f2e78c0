"""The verifier's small exception tree; causes are chained (``raise ... from exc``)."""

from __future__ import annotations


class VerifierError(Exception):
    """Base of every error the verifier raises on purpose."""


class ParameterError(VerifierError, ValueError):
    """A parameter is out of its documented range."""


class RoadMapError(VerifierError, ValueError):
    """A road map file or object is malformed; the message names the offending key."""


class FrameError(VerifierError, ValueError):
    """A point cannot be expressed in the curvilinear frame (too far off the reference path)."""


class InputError(VerifierError, ValueError):
    """A scene (ego state, obstacles, trajectory) is invalid: NaN, negative sizes, too short, off the road."""


class SolverError(VerifierError, RuntimeError):
    """A QP could not be set up, updated or solved to the required accuracy."""
