"""Device memory the engine keeps between bakes, and the budget every bake is held to.

One owner (docs/design.md, "Device memory"): the Engine's DeviceMemory holds a pool of free
buffers for reuse and, per technique, what that technique keeps for the next bake (the SDF
pyramid, the slice stacks). Everything in it has ``release()``; ``DeviceMemory.release()``
frees it all, as the extension does when it is disabled.
"""

from .errors import VolumeGIError

POOL_LIMIT = 512 << 20  # bytes of free buffers kept for reuse at most; beyond, released


class BufferPool:
    """Free READ_WRITE device buffers by (context, size), for reuse between bakes: a fresh
    buffer pays its page faults on first touch, about 30 % of a 64 x 256^2 slices bake on
    PoCL's CPU device."""

    def __init__(self, limit=POOL_LIMIT):
        self.limit = limit
        self._free = {}  # (context pointer, bytes) -> [Buffer]

    def buffer(self, ctx, nbytes):
        """A READ_WRITE buffer of ``nbytes`` on ``ctx``, reused when one is free. Its
        contents are undefined."""
        import pyopencl as cl
        free = self._free.get((ctx.int_ptr, int(nbytes)))
        return free.pop() if free else cl.Buffer(ctx, cl.mem_flags.READ_WRITE, int(nbytes))

    def recycle(self, buf):
        """Give ``buf`` back: kept for reuse while the pool is under its limit, else released."""
        import pyopencl as cl
        if buf.flags != cl.mem_flags.READ_WRITE or self.kept_bytes + buf.size > self.limit:
            buf.release()
        else:
            self._free.setdefault((buf.context.int_ptr, buf.size), []).append(buf)

    @property
    def kept_bytes(self):
        return sum(b.size for bufs in self._free.values() for b in bufs)

    def release(self):
        for bufs in self._free.values():
            for buf in bufs:
                buf.release()
        self._free.clear()


class Kept:
    """What one technique keeps for its next bake: ``key`` says what it was made for (the
    technique compares it), ``items`` maps names to objects with ``release()``, ``state``
    holds plain values (no device memory)."""

    def __init__(self):
        self.key = None
        self.items = {}
        self.state = {}
        self.bytes = 0  # the estimate of the bake that made the items: what they hold at most

    def release(self):
        for item in self.items.values():
            item.release()
        self.items.clear()
        self.state.clear()
        self.key, self.bytes = None, 0


class DeviceMemory:
    """Every device buffer an Engine keeps between bakes: ``pool`` and one Kept per technique."""

    def __init__(self):
        self.pool = BufferPool()
        self._kept = {}

    def kept(self, technique):
        """The Kept of ``technique`` (its method name), made empty on first use."""
        return self._kept.setdefault(technique, Kept())

    def held_bytes(self, besides=None):
        """Device bytes held between bakes by every technique but ``besides``, and the pool."""
        return self.pool.kept_bytes + sum(kept.bytes for name, kept in self._kept.items()
                                          if name != besides and kept.items)

    def release(self, besides=None):
        """Free everything (but what technique ``besides`` keeps): kept objects first (they may
        hand buffers to the pool), then the pool."""
        for name, kept in self._kept.items():
            if name != besides:
                kept.release()
        self.pool.release()


def enforce_budget(estimate, settings, setting, label, low):
    """Refuse a bake whose estimated device memory passes ``settings.memory_mb``.

    estimate(settings) -> bytes, growing with ``settings.<setting>`` (an int). When over
    budget, the message names the largest value of that setting, down to ``low``, that fits
    (found by bisection), under its panel ``label``.
    """
    budget = settings.memory_mb * 2**20
    need = estimate(settings)
    if need <= budget:
        return need
    value = getattr(settings, setting)

    def fits(v):
        try:
            return estimate(settings.replace(**{setting: v})) <= budget
        except VolumeGIError:  # no bake at all at that size (e.g. too few voxels a slice)
            return False
    hint = f"no {label} fits"
    if fits(low):
        lo, hi = low, value  # fits(lo), not fits(hi)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if fits(mid) else (lo, mid)
        hint = f"{label} {lo} fits"
    raise VolumeGIError(f"This bake needs about {need / 2**20:.0f} MB of device memory, over "
                        f"the {settings.memory_mb} MB limit; {hint} (or raise the limit: "
                        "memory_mb, in Blender the extension's preferences)")
