"""Engine.warm_up: every program the bakes use is built (and its kernels launched once) before
the first bake, and nothing is kept afterwards."""

import numpy as np

from volume_gi_addon import BakeSettings, Engine, SceneData, primitives


def test_warm_up_builds_every_program_and_keeps_no_memory():
    engine = Engine()
    engine.warm_up()
    assert {name for name, _ in engine._programs} == {'bvh', 'sdf', 'sky', 'neighbours',
                                                      'slices', 'viewvol', 'texels'}
    assert engine.memory.held_bytes() == 0
    built = dict(engine._programs)
    tris = primitives.plane((0, 0, 0), (2, 2))
    engine.bake(SceneData(tris, np.full((len(tris), 3), 0.8), [[0, 0, 0]], [[0, 0, 1]]),
                BakeSettings(method='SKY'))
    assert dict(engine._programs) == built  # a real bake builds nothing more
