class FactorizationError(ValueError):
    """A control law that cannot be split as asked; the message is one line."""
