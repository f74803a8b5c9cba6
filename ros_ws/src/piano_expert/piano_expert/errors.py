"""The one error of the scripted expert."""


class ExpertError(ValueError):
    """Raised when the expert cannot be built for a trajectory or is called with bad input."""
