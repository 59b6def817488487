"""MuJoCo scenes of a hand and objects: the hand's MJCF with object bodies (free joints) added."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco

from dexray.assets.objects.asset import ObjectAsset

_EMPTY = (
    '<mujoco model="scene"><compiler angle="radian" autolimits="true"/>'
    '<option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>'
    '<visual><quality shadowsize="0" offsamples="0"/><global offwidth="1280" offheight="1280"/>'
    '<headlight ambient="0.35 0.35 0.35" diffuse="0.65 0.65 0.65" specular="0.1 0.1 0.1"/></visual>'
    '<asset><texture name="sky" type="skybox" builtin="gradient" rgb1="0.93 0.94 0.96" rgb2="0.62 0.66 0.72" '
    'width="64" height="64"/></asset><worldbody/></mujoco>'
)


def build_scene(
    hand_mjcf: str | None = None,
    objects: list[tuple[ObjectAsset, tuple, tuple]] | None = None,
    *,
    floor_z: float | None = None,
    visual: bool = True,
) -> tuple[str, dict[str, bytes]]:
    """MJCF text and mesh files for ``MjModel.from_xml_string(xml, assets=files)``.

    ``hand_mjcf``: a hand's MJCF (``HandAsset.mjcf``) or None for objects alone. ``objects``: (object,
    position, quaternion wxyz) triples; bodies are named ``obj0``, ``obj1``… ``floor_z`` adds a floor plane.
    """
    root = ET.fromstring(hand_mjcf or _EMPTY)
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    world = root.find("worldbody")
    files: dict[str, bytes] = {}
    if floor_z is not None:
        ET.SubElement(
            world,
            "geom",
            name="floor",
            type="plane",
            size="1 1 0.01",
            pos=f"0 0 {floor_z:.9g}",
            rgba="0.8 0.8 0.8 1",
            condim="3",
        )
        ET.SubElement(world, "light", pos="0 0 1.5", dir="0 0 -1", directional="true", castshadow="false")
    for i, (obj, pos, quat) in enumerate(objects or []):
        piece = obj.mjcf(name=f"obj{i}", pos=pos, quat=quat, visual=visual)
        asset.extend(piece.asset)
        world.append(piece.body)
        files.update(piece.files)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode"), files


def compile_scene(hand_mjcf: str | None = None, objects=None, **kwargs) -> mujoco.MjModel:
    xml, files = build_scene(hand_mjcf, objects, **kwargs)
    return mujoco.MjModel.from_xml_string(xml, files)
