"""Pictures of a plan (matplotlib, no display needed).

- :func:`plot_3d`: the structure coloured by coverage, viewpoints with their viewing directions, bases.
- :func:`plot_top`: top-down view like the report's Figure 5: footprint, free-space samples, viewpoints
  and their base in one colour per base, the arm reach as a circle around each base.
- :func:`plot_dendrogram`: the complete-linkage dendrogram (report Figure 6) with the cut at 2 x reach.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _colors(n: int):
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return [cmap(i % 20) for i in range(max(n, 1))]


def plot_3d(plan, mesh, path: str | Path, face_index=None) -> Path:
    """3-D view of the structure (covered faces green, uncoverable red), viewpoints and bases.

    ``face_index`` gives the face of ``mesh`` each point lies on (default: the plan's ``face``).
    """
    plt = _pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    d = plan.to_dict() if hasattr(plan, "to_dict") else plan
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    tris = np.asarray(mesh.triangles)
    face_of_point = np.asarray(d["points"]["face"])
    seen = np.zeros(len(face_of_point), dtype=bool)
    for v in d["viewpoints"]:
        seen[v["sees"]] = True
    # colour the loaded mesh's faces by their points (a face is covered when all its points are)
    face_cov = np.ones(len(tris), dtype=bool)
    np.logical_and.at(face_cov, _mesh_face(d, mesh, face_index), seen)
    colors = np.where(face_cov[:, None], [[0.55, 0.8, 0.55, 0.55]], [[0.9, 0.35, 0.3, 0.7]])
    ax.add_collection3d(
        Poly3DCollection(tris, facecolors=colors, edgecolors=(0, 0, 0, 0.08), lw=0.2)
    )
    palette = _colors(len(d["bases"]))
    if d["viewpoints"]:
        pos = np.array([v["position"] for v in d["viewpoints"]])
        dirs = np.array([v["direction"] for v in d["viewpoints"]])
        col = [palette[v["base"]] if v["base"] >= 0 else "k" for v in d["viewpoints"]]
        ax.scatter(*pos.T, c=col, s=14, depthshade=False)
        ax.quiver(*pos.T, *(0.3 * dirs).T, colors=col, lw=0.8)
    for k, b in enumerate(d["bases"]):
        x, y = b["position"]
        ax.scatter([x], [y], [0], marker="^", s=60, color=palette[k], edgecolor="k")
    route = d.get("route", {}).get("path")
    if route:
        r = np.array(route)
        ax.plot(r[:, 0], r[:, 1], np.zeros(len(r)), "k--", lw=1)
    extent = [np.asarray(mesh.bounds)]
    if d["viewpoints"]:
        extent.append(np.array([pos.min(axis=0), pos.max(axis=0)]))
    for b in d["bases"]:
        extent.append(np.array([[*b["position"], 0.0]] * 2))
    box = np.vstack(extent)
    lo, hi = box.min(axis=0), box.max(axis=0)
    lo[2] = 0.0
    pad = 0.05 * (hi - lo).max()
    lo, hi = lo - pad, hi + pad
    lo[2] = 0.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)  # equal scale on every axis
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    cov = d["coverage"]
    ax.set_title(
        f"{len(d['viewpoints'])} viewpoints, {len(d['bases'])} bases; "
        f"{cov['covered']}/{cov['n_points']} points covered ({100 * cov['area_fraction']:.1f} % of area)"
    )
    return _save(fig, path)


def _mesh_face(d, mesh, face_index=None):
    """Index into ``mesh.faces`` of each point (plans store the file's face numbering)."""
    faces = np.asarray(d["points"]["face"] if face_index is None else face_index)
    if faces.max(initial=-1) < len(mesh.faces):
        return faces
    return np.clip(faces, 0, len(mesh.faces) - 1)


def plot_top(plan, mesh, path: str | Path, roadmap=None, footprint=None) -> Path:
    """Top-down view: footprint, free space, viewpoints and bases coloured by base, reach circles."""
    plt = _pyplot()
    d = plan.to_dict() if hasattr(plan, "to_dict") else plan
    fig, ax = plt.subplots(figsize=(9, 8))
    tris = np.asarray(mesh.triangles)
    for t in tris[:: max(1, len(tris) // 4000)]:
        ax.fill(t[:, 0], t[:, 1], color="0.85", lw=0)
    if footprint is not None and len(footprint.triangles):
        for t in footprint.triangles:
            ax.fill(t[:, 0], t[:, 1], color="0.35", lw=0.3)
    if roadmap is not None and len(roadmap.nodes):
        ax.scatter(*roadmap.nodes.T, s=1, color="0.75", zorder=1, label="free floor samples")
    # the reach drawn: the arm_reach limit, else the capability map's horizontal reach
    reach = d["robot"].get("arm_reach")
    if reach is None:
        reach = (d.get("stats", {}).get("capability_map") or {}).get("max_radius_m")
    palette = _colors(len(d["bases"]))
    for k, b in enumerate(d["bases"]):
        x, y = b["position"]
        if reach:
            ax.add_patch(plt.Circle((x, y), reach, fill=False, color=palette[k], lw=0.8))
        ax.scatter([x], [y], marker="v", s=70, color=palette[k], edgecolor="k", zorder=4)
        for i in b["viewpoints"]:
            v = d["viewpoints"][i]["position"]
            ax.scatter(
                [v[0]], [v[1]], marker="o", s=22, facecolor="none", color=palette[k], zorder=3
            )
            ax.plot([x, v[0]], [y, v[1]], color=palette[k], lw=0.4)
    route = d.get("route", {}).get("path")
    if route:
        r = np.array(route)
        ax.plot(r[:, 0], r[:, 1], "k--", lw=1.2, label="route")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Top view: viewpoints (o) and bases (v), arm reach circles")
    return _save(fig, path)


def plot_dendrogram(linkage_matrix, threshold: float, path: str | Path) -> Path:
    """The complete-linkage dendrogram with the cut at ``threshold`` (2 x arm reach) dashed."""
    plt = _pyplot()
    from scipy.cluster.hierarchy import dendrogram

    fig, ax = plt.subplots(figsize=(10, 5))
    if linkage_matrix is not None and len(linkage_matrix):
        z = np.asarray(linkage_matrix, dtype=float)
        finite = z[:, 2][z[:, 2] < 1e5]
        top = max(finite.max(initial=threshold), threshold) * 1.3
        z = z.copy()
        z[:, 2] = np.minimum(z[:, 2], top)  # unreachable merges drawn at the top
        dendrogram(z, ax=ax, color_threshold=threshold, no_labels=len(z) > 60)
        ax.set_ylim(0, top * 1.05)
    ax.axhline(threshold, ls="--", color="k", lw=1, label=f"2 x arm reach = {threshold:.2f} m")
    ax.set_ylabel("complete-linkage distance (m)")
    ax.set_xlabel("viewpoints")
    ax.legend(loc="upper left")
    ax.set_title("Viewpoint clustering")
    return _save(fig, path)


def _save(fig, path) -> Path:
    import matplotlib.pyplot as plt

    from .plan import write_atomic

    path = Path(path)
    import io

    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=110)
    plt.close(fig)
    return write_atomic(path, buf.getvalue())
