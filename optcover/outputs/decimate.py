"""Fewer faces to draw: vertex clustering on a grid, with per-face values aggregated.

Pictures and the 3-D scene draw the structure; a scanned mesh of a million faces makes them slow and
huge while adding nothing a person sees at their resolution. What is *planned* is never decimated:
only what is drawn. :func:`decimate` merges the vertices in each cell of a regular grid (at their
mean), keeps the faces whose corners fall in three different cells (once, whatever their
orientation), and records which drawn face each face of the mesh became (-1 when it collapsed).
:func:`aggregate_min` gives each drawn face the smallest value over the faces it stands for, collapsed
ones included (they pass theirs to the drawn faces around their cells): a gap in coverage never
disappears from the picture, it may only look a little wider. :func:`aggregate_mean` gives the
area-weighted mean instead: what a picture too small to show single faces would blend them into.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..structure.reduce import grid_clusters

#: The search for the finest grid that fits stops once the cells of the fitting grid are at most
#: this factor wider than those of a grid that does not fit.
PRECISION = 1.2


@dataclass(frozen=True)
class Decimated:
    """A mesh drawn with fewer faces.

    Attributes
    ----------
    vertices : (k, 3) float, metres
        One vertex per grid cell holding a vertex of the mesh (the mean of those vertices).
    faces : (m, 3) int
        Faces to draw, indices into ``vertices``.
    owner : (f,) int
        For each face of the original mesh, the drawn face it became, -1 if it collapsed.
    corners : (f, 3) int
        For each face of the original mesh, the vertex (cell) each of its corners went to.
    cell : float, metres
        Edge of the grid cells (0 when the mesh was small enough to keep).
    """

    vertices: np.ndarray
    faces: np.ndarray
    owner: np.ndarray
    corners: np.ndarray
    cell: float

    @property
    def n_faces(self) -> int:
        return len(self.faces)


def decimate(vertices, faces, max_faces: int) -> Decimated:
    """At most ``max_faces`` faces that draw like ``(vertices, faces)``.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (f, 3) int
    max_faces : int
        Largest number of faces to draw (>= 1).

    Returns
    -------
    Decimated
        The mesh itself (``cell`` 0, ``owner`` the identity) when it has at most ``max_faces``
        faces; else the clustering on the finest grid found (to :data:`PRECISION`) that keeps at
        most ``max_faces`` faces.
    """
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    if max_faces < 1:
        raise ValueError(f"max_faces must be at least 1, got {max_faces}")
    if len(faces) <= max_faces:
        return Decimated(vertices, faces, np.arange(len(faces)), faces, 0.0)
    # the total area only guides the first grid: a sample of the faces estimates it
    sample = faces[:: max(1, len(faces) // 20_000)]
    tri = vertices[sample]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).mean() * len(faces)
    lo = vertices.min(axis=0)
    span = max(float(np.ptp(vertices, axis=0).max()), 1e-9)
    # a surface of area A crosses about A / h^2 cells of edge h, with two faces per vertex
    finest = 1e-6 * span  # (a mesh that fits even there has duplicate faces: they merge)
    cell = float(np.clip(np.sqrt(2.0 * float(area) / max_faces), finest, span))
    fits, too_fine = None, 0.0  # the coarsest grid known too fine, the finest known to fit
    while fits is None or (fits.cell > PRECISION * too_fine and fits.cell > finest):
        trial = _cluster(vertices, faces, lo, cell)
        if trial.n_faces <= max_faces:
            fits = trial
        else:
            too_fine = cell
        if fits is None:  # faces fall about as the square of the cell: aim a little past
            cell = min(cell * 1.05 * np.sqrt(trial.n_faces / max_faces), 2.0 * span)
        elif too_fine == 0.0:
            shrink = max(1.05 * np.sqrt(max_faces / max(trial.n_faces, 1)), PRECISION)
            cell = max(cell / shrink, finest)
        else:
            cell = float(np.sqrt(fits.cell * too_fine))
    return fits


def decimate_mesh(mesh, max_faces: int) -> Decimated:
    """:func:`decimate` of a ``trimesh.Trimesh``, kept in the mesh's cache (which trimesh clears
    when the mesh changes): pictures of one plan draw the same mesh several times."""
    key = f"optcover_decimated_{int(max_faces)}"
    cached = mesh._cache[key]  # (indexing the cache verifies the mesh is unchanged)
    if cached is None:
        cached = decimate(mesh.vertices, mesh.faces, max_faces)
        mesh._cache[key] = cached
    return cached


def _cluster(vertices, faces, lo, cell: float) -> Decimated:
    g = grid_clusters(vertices, faces, cell, lo)
    return Decimated(g.centre, g.corners[g.kept], g.of_face, g.corners, float(cell))


def aggregate_min(decimated: Decimated, values, missing: int = -1) -> np.ndarray:
    """Each drawn face's smallest value over the mesh faces it stands for.

    Parameters
    ----------
    decimated : Decimated
    values : (f,) int
        A value per face of the original mesh (e.g. how many viewpoints see it).
    missing : int
        The value meaning "no data" (a face without inspection points): ignored unless every face
        a drawn face stands for has it.

    Returns
    -------
    (m,) int
        Faces that collapsed pass their value to every drawn face with a corner in their cells.
    """
    values = np.asarray(values, dtype=np.int64)
    big = np.iinfo(np.int64).max
    v = np.where(values == missing, big, values)
    out = np.full(decimated.n_faces, big, dtype=np.int64)
    kept = decimated.owner >= 0
    np.minimum.at(out, decimated.owner[kept], v[kept])
    gone = np.flatnonzero(~kept)
    if len(gone):
        at_cell = np.full(len(decimated.vertices), big, dtype=np.int64)
        np.minimum.at(at_cell, decimated.corners[gone].ravel(), np.repeat(v[gone], 3))
        out = np.minimum(out, at_cell[decimated.faces].min(axis=1))
    out[out == big] = missing
    return out


def aggregate_mean(decimated: Decimated, values, weights) -> np.ndarray:
    """Each drawn face's mean value over the mesh faces it stands for, weighted (by area, say).

    Parameters
    ----------
    decimated : Decimated
    values : (f,) float
        A value per face of the original mesh; NaN for "no data" (left out of the mean).
    weights : (f,) float
        A weight per face of the original mesh (its area).

    Returns
    -------
    (m,) float
        NaN where no face with data stands behind a drawn face. Collapsed faces are left out.
    """
    values = np.asarray(values, dtype=float)
    weights = np.asarray(weights, dtype=float)
    use = (decimated.owner >= 0) & np.isfinite(values)
    owner = decimated.owner[use]
    total = np.bincount(owner, weights=weights[use], minlength=decimated.n_faces)
    summed = np.bincount(owner, weights=(weights * np.where(use, values, 0.0))[use],
                         minlength=decimated.n_faces)  # fmt: skip
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, summed / total, np.nan)
