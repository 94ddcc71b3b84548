"""Partial refresh of a traced per-receiver quantity, for the live preview (docs/design.md,
Live preview): after a change, a bake traces only the receivers whose value went stale, for
about a time budget, and the others keep the value they had until later bakes catch up.

The receivers are taken in a fixed scattered order, so each share is spread over the whole
scene rather than one object at a time; a bake without a budget traces every stale receiver
and so equals a full bake.
"""

import math

import numpy as np

MIN_SHARE = 1 / 256  # of the receivers a budgeted bake traces at least: it catches up in
# at most 256 bakes however small the budget (a share's fixed cost counts against it)


class Refresh:
    """``values``: (N, width) float32, the last traced value of each of N receivers; which are
    ``fresh`` for ``key`` (what they were traced for: a change of key makes them all stale);
    and the seconds one receiver took to trace, measured on the last share."""

    def __init__(self, count, width=1):
        self.values = np.zeros((count, width), np.float32)
        self.fresh = np.zeros(count, bool)
        self.known = np.zeros(count, bool)  # traced once, for any key: a value to show
        self.order = np.random.default_rng(0).permutation(count)
        self.position = np.empty(count, np.int64)  # of each receiver in ``order``
        self.position[self.order] = np.arange(count)
        # Where in ``order`` the next share starts, kept through a new key: while a light is
        # dragged every update has a new key, and each share starts where the last one ended,
        # so the updates go round every receiver rather than the first share over and over.
        self.cursor = 0
        self.key = None
        self.seconds_each = None

    def matches(self, count, width):
        return self.values.shape == (count, width)

    def due(self, key, budget_s=0.0):
        """The receivers to trace now, for ``key``: every stale one, or with a budget (> 0)
        every one never traced and, of the others from the cursor on, as many as took about
        ``budget_s`` seconds last time, at least MIN_SHARE of them."""
        if key != self.key:
            self.fresh[:] = False
            self.key = key
        order = np.roll(self.order, -self.cursor)
        stale = order[~self.fresh[order]]
        if budget_s > 0 and self.seconds_each:
            known = self.known[stale]
            count = max(int(budget_s / self.seconds_each), math.ceil(MIN_SHARE * len(order)))
            stale = np.concatenate([stale[~known], stale[known][:count]])
        return stale

    def store(self, index, values, seconds):
        """Keep the values traced for receivers ``index`` (in ``seconds``)."""
        if not len(index):
            return
        self.values[index] = np.asarray(values, np.float32).reshape(len(index), -1)
        self.fresh[index] = self.known[index] = True
        self.seconds_each = max(seconds, 1e-9) / len(index)
        self.cursor = int(self.position[index[-1]] + 1) % len(self.order)

    @property
    def pending(self):
        """How many receivers are still stale."""
        return int(len(self.fresh) - self.fresh.sum())
