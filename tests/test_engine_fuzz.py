"""A short run of the fuzzer (tools/fuzz.py): random small scenes, every method, bad input of
every kind; each bake succeeds with finite colours or stops with a VolumeGIError."""

from tools import fuzz

import reference as ref


def test_random_scenes_bake_or_refuse_cleanly():
    outcomes, failures, _ = fuzz.run(60, seed=1, engine=ref.engine())
    assert failures == []
    # The scenes are not all refused: the fuzzer reaches the kernels.
    assert outcomes['baked'] >= 20, outcomes
