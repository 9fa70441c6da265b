"""Make the bundled default structure: an elevated horizontal tank on four legs.

A horizontal cylindrical tank 5 m long (axis along x), 1.2 m across, its underside 1.0 m above the
floor, standing on four square legs that reach 0.1 m into the tank (overlapping closed bodies, as CAD
exports often are). Faces are subdivided to at most ``--max-edge`` metres so that the inspection points
(face centroids) are spread over the surface. Run from the repository root:

    python data/make_tank.py            # writes data/tank.stl
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import trimesh

LENGTH = 5.0  # m, along x
RADIUS = 0.6  # m
UNDERSIDE = 1.0  # m above the floor
LEG_SIDE = 0.12  # m
LEG_INSET = 0.6  # m from each end cap
SECTIONS = 24


def tank_body(n_rings: int, sections: int = SECTIONS) -> trimesh.Trimesh:
    """Closed cylinder along x: an even grid of triangles on the side, fans on the end caps."""
    xs = np.linspace(-LENGTH / 2, LENGTH / 2, n_rings + 1)
    angles = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = np.column_stack([np.zeros(sections), RADIUS * np.cos(angles), RADIUS * np.sin(angles)])
    vertices = np.vstack([ring + [x, 0.0, 0.0] for x in xs] + [[[xs[0], 0, 0], [xs[-1], 0, 0]]])
    faces = []
    for i in range(n_rings):
        for j in range(sections):
            a, b = i * sections + j, i * sections + (j + 1) % sections
            c, d = a + sections, b + sections
            faces += [[a, b, d], [a, d, c]]
    first, last = len(vertices) - 2, len(vertices) - 1
    top = n_rings * sections
    for j in range(sections):
        k = (j + 1) % sections
        faces.append([first, k, j])
        faces.append([last, top + j, top + k])
    body = trimesh.Trimesh(vertices, faces, process=True)
    body.fix_normals()
    return body


def make_tank(max_edge: float = 0.4) -> trimesh.Trimesh:
    """The tank as one mesh of five closed, overlapping bodies, z up, floor at z = 0."""
    body = tank_body(n_rings=int(np.ceil(LENGTH / max_edge)))
    body.apply_translation([0.0, 0.0, UNDERSIDE + RADIUS])
    parts = [body]
    leg_top = UNDERSIDE + 0.1
    for sx in (-1, 1):
        for sy in (-1, 1):
            leg = trimesh.creation.box(extents=[LEG_SIDE, LEG_SIDE, leg_top])
            leg.apply_translation([sx * (LENGTH / 2 - LEG_INSET), sy * RADIUS * 0.6, leg_top / 2])
            v, f = trimesh.remesh.subdivide_to_size(leg.vertices, leg.faces, max_edge=max_edge)
            parts.append(trimesh.Trimesh(v, f, process=True))
    return trimesh.util.concatenate(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).with_name("tank.stl")))
    parser.add_argument("--max-edge", type=float, default=0.4)
    args = parser.parse_args()
    mesh = make_tank(args.max_edge)
    mesh.export(args.out)
    print(f"{args.out}: {len(mesh.faces)} faces, bounds {mesh.bounds.round(3).tolist()}")


if __name__ == "__main__":
    main()
