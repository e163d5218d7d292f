"""Read a facedrive FBX with ufbx, an FBX reader independent of Blender, into an NPZ: run as a script.

    python tests/export/ufbx_read.py TAKE.fbx N_FRAMES OUT.npz

In a process of its own: ufbx's Python objects point into their scene's memory without
holding it, and freeing the scene before them crashes the interpreter (seen in one of three
benchmark runs). So nothing is freed here: the garbage collector is off, the scene and its
objects stay alive, and the process leaves with os._exit once the NPZ is written.
"""

from __future__ import annotations

import gc
import os
import sys

import numpy as np
import ufbx


_KEPT = []  # the scene and its objects, never freed before the process ends


def read(path: str, n_frames: int) -> dict:
    scene = ufbx.load_file(path)
    settings, stack = scene.settings, scene.anim_stacks[0]
    (fbx_mesh,) = scene.meshes
    (node,) = [n for n in scene.nodes if n.mesh is not None]
    transform = node.local_transform
    channels = list(fbx_mesh.blend_deformers[0].channels)
    uv = fbx_mesh.vertex_uv
    rate = settings.frames_per_second
    vertices = np.array(fbx_mesh.vertices, copy=True)
    offsets = np.zeros((len(channels), len(vertices), 3))
    for k, channel in enumerate(channels):
        offsets[k, np.array(channel.target_shape.offset_vertices, copy=True)] = np.array(
            channel.target_shape.position_offsets, copy=True)
    weights = np.array([[ufbx.evaluate_blend_weight(scene.anim, c, f / rate) for c in channels]
                        for f in range(n_frames)])
    found = dict(unit_meters=settings.unit_meters, fps=rate, time_begin=stack.time_begin, time_end=stack.time_end,
                 scale=np.array([transform.scale.x, transform.scale.y, transform.scale.z]),
                 rotation_w=transform.rotation.w, vertices=vertices, offsets=offsets, weights=weights,
                 record=ufbx.find_prop(node.props, "facedrive").value_str,
                 names=np.array([c.name for c in channels]),
                 corner_uv=np.array(uv.values, copy=True)[np.array(uv.indices, copy=True)])
    _KEPT.extend([scene, settings, stack, fbx_mesh, node, transform, channels, uv])
    return found


if __name__ == "__main__":
    gc.disable()
    fbx, count, out = sys.argv[1:4]
    np.savez(out, **read(fbx, int(count)))
    sys.stdout.flush()
    os._exit(0)
