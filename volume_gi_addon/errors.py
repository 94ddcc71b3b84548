"""The one error type the engine raises; operators turn it into ``report({'ERROR'}, ...)``."""


class VolumeGIError(Exception):
    """A bake cannot go ahead; the message is written for the artist who pressed Bake."""
