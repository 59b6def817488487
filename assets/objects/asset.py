"""An object for grasping: its watertight mesh, content hash, mass properties and collision model, and the
MJCF that puts it in a MuJoCo scene."""

from __future__ import annotations

import hashlib
import io
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
import trimesh

from dexray.assets.hands.surface import CollisionGeom, sample_surface
from dexray.assets.objects.geometry import mesh_key

_MJ_TYPES = {"box", "capsule", "sphere", "cylinder", "ellipsoid", "mesh"}


def content_hash(mesh: trimesh.Trimesh) -> str:
    """sha256 of the mesh's vertices rounded to 1 µm and its faces (hex)."""
    return hashlib.sha256(mesh_key(mesh)).hexdigest()


@dataclass
class MjcfObject:
    """MJCF pieces for one object: ``asset`` and ``body`` XML elements, and mesh files for
    ``MjModel.from_xml_string(xml, assets=files)`` (binary STL bytes by file name)."""

    asset: list[ET.Element]
    body: ET.Element
    files: dict[str, bytes]


@dataclass
class ObjectAsset:
    """A rigid object in its own frame, in metres.

    - ``mesh``: the watertight surface (visual mesh; mass properties and ``content_hash`` come from it).
    - ``collision``: convex parts in the object frame: MuJoCo primitives (objects built from primitives) or
      convex meshes (``type == "mesh"``, from CoACD or the convex hull); ``collision_kind`` says which.
    - ``mass`` [kg] from ``density`` [kg/m³]; ``com`` and ``inertia`` (3×3 about the COM, object axes).
    Library objects have their COM at the origin; imported meshes keep the file's frame.
    """

    id: str
    category: str
    mesh: trimesh.Trimesh
    collision: list[CollisionGeom]
    collision_kind: str
    density: float
    description: str = ""
    source: str = "library"
    content_hash: str = field(init=False)

    def __post_init__(self) -> None:
        self.content_hash = content_hash(self.mesh)

    @property
    def volume(self) -> float:
        return float(self.mesh.volume)

    @property
    def mass(self) -> float:
        return self.density * self.volume

    @property
    def com(self) -> np.ndarray:
        return np.asarray(self.mesh.center_mass, float)

    @property
    def inertia(self) -> np.ndarray:
        m = self.mesh.copy()
        m.density = self.density
        return np.asarray(m.moment_inertia, float)  # about the COM

    @property
    def extents(self) -> np.ndarray:
        return np.asarray(self.mesh.extents, float)

    def sample_surface(self, n: int, rng=None) -> tuple[np.ndarray, np.ndarray]:
        """~``n`` area-uniform points and outward normals on the surface. Objects built from primitives
        are sampled on the exact primitives (outer surface of their union); others on the mesh."""
        rng = np.random.default_rng(rng)
        if self.collision_kind == "primitives":
            pts, nrm, _ = sample_surface(self.collision, n, rng)
            return pts, nrm
        pts, face = trimesh.sample.sample_surface(self.mesh, n, seed=int(rng.integers(2**31)))
        return np.asarray(pts), np.asarray(self.mesh.face_normals[face])

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the collision model (negative inside): exact for primitives, the convex parts'
        plane distance otherwise."""
        return np.min([g.signed_distance(points) for g in self.collision], axis=0)

    # --- MJCF ----------------------------------------------------------------------------------------
    def mjcf(
        self,
        name: str | None = None,
        pos=(0.0, 0.0, 0.0),
        quat=(1.0, 0.0, 0.0, 0.0),
        *,
        free: bool = True,
        visual: bool = True,
        rgba=(0.85, 0.55, 0.25, 1.0),
        friction=(1.0, 0.02, 0.0001),
    ) -> MjcfObject:
        """The object as a body (free joint unless ``free=False``) with explicit inertia, collision geoms
        in group 3 and, with ``visual``, the visual mesh in group 2."""
        name = name or _safe(self.id)
        assets, files = [], {}
        body = ET.Element("body", name=name, pos=_v(pos), quat=_v(quat))
        if free:
            ET.SubElement(body, "freejoint", name=f"{name}_free")
        inertia = self.inertia
        ET.SubElement(
            body,
            "inertial",
            pos=_v(self.com),
            mass=_f(self.mass),
            fullinertia=_v(
                [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
            ),
        )
        common = {
            "group": "3",
            "contype": "1",
            "conaffinity": "1",
            "condim": "4",
            "friction": _v(friction),
            "rgba": _v(rgba),
            "density": "0",
        }
        for i, g in enumerate(self.collision):
            attrs = {"name": f"{name}_c{i}", "pos": _v(g.pos), "quat": _v(_mat_to_quat(g.rot)), **common}
            if g.type == "mesh":
                mname = f"{name}_part{i}"
                assets.append(
                    ET.Element("mesh", name=mname, vertex=_v(g.vertices.ravel()), face=_iv(g.faces.ravel()))
                )
                attrs.update(type="mesh", mesh=mname)
            else:
                attrs.update(
                    type=g.type, size=_v(g.size[: {"box": 3, "sphere": 1, "ellipsoid": 3}.get(g.type, 2)])
                )
            ET.SubElement(body, "geom", attrs)
        if visual:
            fname = f"{name}_visual.stl"
            buf = io.BytesIO()
            self.mesh.export(buf, file_type="stl")
            files[fname] = buf.getvalue()
            assets.append(ET.Element("mesh", name=f"{name}_visual", file=fname))
            ET.SubElement(
                body,
                "geom",
                name=f"{name}_vis",
                type="mesh",
                mesh=f"{name}_visual",
                group="2",
                contype="0",
                conaffinity="0",
                density="0",
                rgba=_v(rgba),
            )
        return MjcfObject(assets, body, files)


def _mat_to_quat(m: np.ndarray) -> np.ndarray:
    from dexray.assets.hands.builder import mat_to_quat

    return mat_to_quat(m)


def _safe(s: str) -> str:
    return "".join(c if c.isalnum() or c == "_" else "_" for c in s)


def _f(x: float) -> str:
    return f"{float(x):.9g}"


def _v(v) -> str:
    return " ".join(_f(0.0 if abs(float(x)) < 1e-15 else x) for x in np.ravel(v))


def _iv(v) -> str:
    return " ".join(str(int(x)) for x in v)
