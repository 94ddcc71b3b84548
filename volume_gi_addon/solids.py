"""The sky's solids: each object's inside, kept in the object's own space, so that a rigid
object that moves is not voxelised again (docs/design.md, Covered receivers). The covered
test asks whether a point lies inside any of them (kernel 'covered', cl/sky.cl inside_any).

Each object's volume is the SDF's level 0 over its own triangles alone, band and flood-fill
sign (sdf.build_pyramid with coarse=False), in a grid of its own space whose voxel is no
coarser in the world than the scene's; it is kept by the object's key (its geometry in its
own space) and that voxel, so instances of one mesh share one volume.
"""

import math

import numpy as np
import pyopencl as cl

from . import grid as gridmod, sdf
from .clctx import upload
from .scene import SceneObject

RECORD = 7  # float4s per solid: its grid's origin and voxel, its upper corner, the three
# rows of the world -> own-space matrix, the world box it lies in (lo, hi)
LADDER = 8  # voxels are kept on a ladder of 2^(1/LADDER) steps: a move that changes the
# scene's bounds a little changes no solid's voxel
MARGIN = 2  # empty voxels round each solid (its flood starts from an empty border)


def objects_of(scene, digest):
    """``scene.objects``, or for a scene without them one object of all its triangles in
    world space, keyed by their ``digest``."""
    if scene.objects:
        return scene.objects
    return (SceneObject(0, len(scene.triangles), np.eye(4), digest),)


def own_voxel(matrix, h):
    """The voxel (own-space metres) of an object whose ``matrix`` maps its space to the
    world, for a scene voxel ``h``: no coarser than h in the world along any axis (h over
    the matrix's largest stretch), rounded down onto the ladder."""
    stretch = float(np.linalg.norm(np.asarray(matrix, np.float64)[:3, :3], 2))
    return 2.0 ** (math.floor(LADDER * math.log2(h / stretch)) / LADDER)


def estimate_bytes(scene, grid):
    """Device bytes the solids of ``scene`` take with scene grid ``grid`` at most: per
    object (once per key) a level 0 over its world box, which holds its own box in any
    rotation, and the voxeliser's scratch."""
    if not scene.objects:
        return gridmod.estimate_bytes(grid)
    h, total, seen = grid.h, 0, set()
    for obj in scene.objects:
        if obj.key in seen:
            continue
        seen.add(obj.key)
        lo, hi = gridmod.bounds(scene.triangles[obj.start:obj.start + obj.count])
        total += gridmod.estimate_bytes(gridmod.grid_at(lo, hi, own_voxel(np.eye(4), h),
                                                        MARGIN))
    return total


def record(own, slot, matrix, triangles, h):
    """(RECORD, 4) float32: the kernel's record of a solid whose level 0 over grid ``own``
    is level record ``slot``, of an object that ``matrix`` maps into the world, its world
    ``triangles`` boxed with two scene voxels ``h`` round them."""
    m = np.linalg.inv(np.asarray(matrix, np.float64))
    lo, hi = gridmod.bounds(triangles)
    return np.array([(*own.origin, own.h), (*own.upper, slot), m[0], m[1], m[2],
                     (*(lo - 2 * h), 0.0), (*(hi + 2 * h), 0.0)], np.float32)


class Solids:
    """Kept between bakes (under the sky's memory): the level 0 of each solid by (key,
    voxel), and the last packing of those in use into one buffer."""

    def __init__(self):
        self.volumes = {}
        self.packed = None  # (the keys in order, volume buffer, level records buffer)

    def update(self, queue, program, scene, digest, grid, timings):
        """The solids of ``scene`` with scene grid ``grid``: (volumes buffer, level records,
        solid records, count) for kernel 'covered'. Volumes not in use are released, new
        ones built from their objects' triangles taken into their own space (the stages of
        sdf.build_pyramid added up in ``timings`` when any was built); a scene without
        objects is one solid in ``grid`` itself, its triangles' ``digest``."""
        objects = objects_of(scene, digest)
        keys = ([(o.key, own_voxel(o.matrix, grid.h)) for o in objects] if scene.objects
                else [(digest, grid)])
        for obj, key in zip(objects, keys):
            if key in self.volumes:
                continue
            m = np.asarray(obj.matrix, np.float64)
            world = scene.triangles[obj.start:obj.start + obj.count].astype(np.float64)
            own = ((world - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T).astype(np.float32)
            lo, hi = gridmod.bounds(own)
            stages = {}
            self.volumes[key] = sdf.build_pyramid(
                queue, program, own, np.zeros((len(own), 3), np.float32),
                gridmod.grid_at(lo, hi, key[1], MARGIN) if scene.objects else grid,
                timings=stages, coarse=False)
            for stage, seconds in stages.items():
                timings[stage] = timings.get(stage, 0.0) + seconds
        for key in set(self.volumes) - set(keys):
            self.volumes.pop(key).release()
        order = list(dict.fromkeys(keys))
        if self.packed is None or self.packed[0] != order:
            self._pack(queue, order)
        slot = {key: i for i, key in enumerate(order)}
        records = np.stack([record(self.volumes[key].grid, slot[key], obj.matrix,
                                   scene.triangles[obj.start:obj.start + obj.count], grid.h)
                            for obj, key in zip(objects, keys)])
        return self.packed[1], self.packed[2], records, len(objects)

    def _pack(self, queue, order):
        if self.packed is not None:
            self.packed[1].release()
            self.packed[2].release()
        sizes = [int(self.volumes[key].levels[0, :3].prod()) for key in order]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        buffer = cl.Buffer(queue.context, cl.mem_flags.READ_ONLY, 16 * max(int(offsets[-1]), 1))
        levels = np.zeros((len(order), 4), np.int32)
        for i, key in enumerate(order):
            volume = self.volumes[key]
            cl.enqueue_copy(queue, buffer, volume.buffer, byte_count=16 * sizes[i],
                            dst_offset=16 * int(offsets[i]))
            levels[i] = (*volume.levels[0, :3], offsets[i])
        self.packed = (order, buffer, upload(queue.context, levels))

    def release(self):
        for volume in self.volumes.values():
            volume.release()
        self.volumes.clear()
        if self.packed is not None:
            self.packed[1].release()
            self.packed[2].release()
            self.packed = None
