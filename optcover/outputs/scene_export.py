"""The plan's 3-D scene (:func:`optcover.scene.build_scene`) written as files a person can open:
``scene.glb`` and a self-contained ``scene.html``.

:func:`write_scene` writes the GLB with glTF's y-up convention (the scene is rotated about x by -90
degrees: plan z becomes glTF y) and the HTML viewer of ``trimesh.viewer.notebook.scene_to_html``,
which embeds three.js and the GLB as base64 and fetches nothing, with a legend of the colours
(:func:`legend_html`, an element ``#optcover-legend`` over the view). When the plan holds a mission
(``mission.stops``), the page also plays it: the robot's collision shapes posed by forward
kinematics at up to :data:`~optcover.outputs.scene_robot.FRAME_RATE` frames a second
(:mod:`.scene_robot`), with play/pause, a time slider and a readout (:mod:`.scene_player`); without
one, or when the plan's robot cannot be loaded (a warning is logged), the page has no player.
"""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import numpy as np

from ..errors import InternalError, OptcoverError
from ..plan.record import plan_view, write_atomic
from .scene import COVERAGE_COLORS, NO_POINT_COLOR, base_color, build_scene
from .scene_player import DATA_MARKER, player_html
from .scene_robot import robot_frames_or_none
from .scene_shapes import LEGEND_SPACE

log = logging.getLogger(__name__)

HEADLIGHT = 0.75
"""Intensity of the HTML viewer's light at the camera (trimesh's template uses 1.75)."""

#: Plan frame (z up) to glTF frame (y up): rotation of -90 degrees about x.
Z_UP_TO_Y_UP = np.array(
    [[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]],
)


def write_scene(plan, mesh, out_dir, face_index=None, robot=None) -> tuple[Path, Path]:
    """Write ``scene.glb`` and a self-contained ``scene.html`` of :func:`build_scene`.

    Parameters
    ----------
    plan : optcover.plan.Plan or dict
    mesh : trimesh.Trimesh
    out_dir : str or Path
        Created if missing.
    face_index : (n_points,) int, optional
    robot : optcover.robot.RobotModel, optional
        The plan's robot, for the mission player (default: loaded from the plan's robot files,
        :func:`optcover.outputs.scene_robot.plan_robot`; only when the plan holds a mission).

    Returns
    -------
    glb_path, html_path : Path

    Notes
    -----
    The GLB is :func:`gltf_ready`: y up as glTF requires (plan z is glTF y), matte materials, linear
    vertex colours. The HTML is :func:`scene_html`: trimesh's three.js viewer with the GLB inlined as
    base64, the legend of :func:`legend_html` and, with a mission, its player
    (:func:`~optcover.outputs.scene_player.player_html`); it opens from disk without a server or
    network. The GLB holds no robot.
    """
    scene = build_scene(plan, mesh, face_index=face_index)
    out_dir = Path(out_dir)
    yup = gltf_ready(scene)
    glb = yup.export(file_type="glb")
    body, data = legend_html(plan_view(plan), scene), {}
    frames = robot_frames_or_none(plan, robot, plan_dir=out_dir)
    if frames is not None:
        body += player_html(frames)
        data[DATA_MARKER] = json.dumps(frames.to_json(), separators=(",", ":"))
    html = scene_html(yup, glb=glb, legend=body, data=data)
    glb_path = write_atomic(out_dir / "scene.glb", glb)
    html_path = write_atomic(out_dir / "scene.html", html)
    log.info("scene: %s (%d bytes), %s (%d bytes)", glb_path, len(glb), html_path, len(html))
    return glb_path, html_path


def gltf_ready(scene):
    """A copy of a scene from :func:`build_scene` prepared for glTF viewers.

    glTF is y up, so the copy is rotated by :data:`Z_UP_TO_Y_UP` (geometry untouched, the transform
    sits on the nodes). A mesh with plain colours would get glTF's default material, which is fully
    metallic and renders almost black without an environment map: each mesh gets a matte PBR material
    (metallic 0, roughness 0.85) with its colours as vertex colours (``COLOR_0``), converted from sRGB
    to linear as glTF requires.

    Parameters
    ----------
    scene : trimesh.Scene

    Returns
    -------
    trimesh.Scene
    """
    import trimesh
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    out = scene.copy()
    for name, geom in list(out.geometry.items()):
        if not isinstance(geom, trimesh.Trimesh) or geom.visual.kind not in ("face", "vertex"):
            continue
        colors = srgb_to_linear(geom.visual.vertex_colors)
        double = name in ("structure", "route_ribbon")
        geom.visual = TextureVisuals(
            material=PBRMaterial(
                name="matte_double" if double else "matte",
                baseColorFactor=[255, 255, 255, 255],
                metallicFactor=0.0,
                roughnessFactor=0.85,
                doubleSided=double,
            )
        )
        geom.visual.vertex_attributes["color"] = colors
    out.apply_transform(Z_UP_TO_Y_UP)
    meta = dict(out.metadata.get("optcover", {}))
    if "camera_target" in meta:
        meta["camera_target"] = (Z_UP_TO_Y_UP[:3, :3] @ np.asarray(meta["camera_target"])).tolist()
    meta["frame"] = "glTF, y up (plan z is y, plan y is -z), metres"
    out.metadata["optcover"] = meta
    return out


def srgb_to_linear(colors) -> np.ndarray:
    """sRGB colours to linear ones (alpha kept), as glTF's ``COLOR_0`` wants them.

    Parameters
    ----------
    colors : (n, 3) or (n, 4) uint8

    Returns
    -------
    (n, 3) or (n, 4) uint8
    """
    c = np.asarray(colors, dtype=np.uint8)
    x = c[:, :3] / 255.0
    lin = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    out = c.copy()
    out[:, :3] = np.round(lin * 255.0).astype(np.uint8)
    return out


def scene_html(scene, glb: bytes | None = None, legend: str = "", data=None) -> str:
    """Self-contained HTML viewer of a y-up scene (:func:`gltf_ready`): three.js and GLB inlined.

    trimesh's viewer, changed in four places when its template has the expected text (else a
    warning is logged and the page still works): sRGB output, since the GLB's colours are linear; a
    softer headlight (:data:`HEADLIGHT`) and a hemisphere fill light, so faces turned away from the
    camera stay readable; and the orbit target taken from ``scene.metadata["optcover"]
    ["camera_target"]`` instead of the centre of the scene's box, which keeps the framing of
    :func:`build_scene`, with the picture moved right beside the legend (:data:`LEGEND_SPACE`).

    Parameters
    ----------
    scene : trimesh.Scene
    glb : bytes, optional
        The scene already exported as GLB (saves exporting it again).
    legend : str
        HTML put at the end of the page's body (:func:`legend_html`, the mission player).
    data : dict, optional
        Marker -> text put in its place after the network check (data in ``legend``, not code).

    Returns
    -------
    str

    Raises
    ------
    InternalError
        If the page would load anything from the network (it never has with trimesh 4-5): our
        promise of a self-contained page broken, not bad input.
    """
    import base64

    html = _viewer_template()
    target = scene.metadata.get("optcover", {}).get("camera_target")
    edits = [
        (
            "renderer=new THREE.WebGLRenderer({antialias:true});",
            "renderer.outputEncoding=THREE.sRGBEncoding;",
        ),
        ("new THREE.DirectionalLight(0xffffff,1.75)", None),
        ("scene.add(tracklight);", "scene.add(new THREE.HemisphereLight(0xffffff,0x777777,0.55));"),
    ]
    if target is not None and np.all(np.isfinite(target)):
        x, y, z = (float(c) for c in target)
        # the picture moves right by half the legend's space (the orbit centre stays)
        shift = -LEGEND_SPACE / 2
        edits.append(
            (
                "centerControls(scene,camera,controls);",
                f"@controls.target.set({x:.6g},{y:.6g},{z:.6g});controls.update();"
                f"camera.setViewOffset(1,1,{shift:g},0,1,1);camera.updateProjectionMatrix();",
            )
        )
    for marker, extra in edits:
        if marker not in html:
            log.warning(
                "trimesh's viewer template changed (%r not found): colours may be off", marker
            )
        elif extra is None:
            html = html.replace(marker, marker.replace("1.75", str(HEADLIGHT)), 1)
        elif extra.startswith("@"):  # replace instead of append
            html = html.replace(marker, extra[1:], 1)
        else:
            html = html.replace(marker, marker + extra, 1)
    if legend:
        html = (
            html.replace("</body>", legend + "</body>", 1) if "</body>" in html else html + legend
        )
    remote = remote_references(html)  # the page around the GLB: base64 holds no such text
    if remote:
        raise InternalError(f"the HTML viewer would fetch remote resources: {remote[:3]}")
    glb = scene.export(file_type="glb") if glb is None else glb
    for marker, text in (data or {}).items():
        html = html.replace(marker, text, 1)
    return html.replace(_PAYLOAD, base64.b64encode(glb).decode("ascii"), 1)


#: Where trimesh's viewer template takes the scene's GLB, base64-encoded.
_PAYLOAD = "$B64GLTF"


def _viewer_template() -> str:
    """trimesh's three.js viewer page (what ``trimesh.viewer.notebook.scene_to_html`` fills in)."""
    from trimesh import resources, util

    try:
        archive = util.decompress(resources.get_bytes("templates/viewer.zip"), file_type="zip")
        page = archive["viewer.html.template"].read().decode("utf-8")
    except (KeyError, OSError, ValueError) as exc:
        raise OptcoverError(f"trimesh's HTML viewer template is missing ({exc})") from None
    if _PAYLOAD not in page:
        raise OptcoverError(f"trimesh's HTML viewer template has no {_PAYLOAD} to fill in")
    return page


def legend_html(plan, scene) -> str:
    """The legend of the scene's colours, as an HTML element ``#optcover-legend`` over the view.

    Coverage counts (:data:`COVERAGE_COLORS`, :data:`NO_POINT_COLOR`) with how many drawn faces
    have each, one swatch per base (:func:`base_color`) with its number and viewpoint count, the
    route and the floor grid, and how many of the mesh's faces are drawn.

    Parameters
    ----------
    plan : dict
        The plan's dict form (:func:`optcover.plan.plan_view`).
    scene : trimesh.Scene
        From :func:`build_scene` (its ``structure`` says what was drawn).

    Returns
    -------
    str
    """
    from html import escape

    meta = scene.geometry["structure"].metadata if "structure" in scene.geometry else {}
    colors = scene.geometry["structure"].visual.face_colors if "structure" in scene.geometry else []
    drawn = np.asarray(colors, dtype=np.uint8)[:, :3] if len(colors) else np.zeros((0, 3), np.uint8)

    def swatch(rgb, kind: str, label: str, title: str = "") -> str:
        hexa = "#" + "".join(f"{int(c):02x}" for c in rgb[:3])
        tip = f' title="{escape(title)}"' if title else ""
        return (
            f'<div class="ocl-row" data-legend="{kind}"{tip}><span class="ocl-sw" '
            f'style="background:{hexa}"></span>{escape(label)}</div>'
        )

    def n_drawn(rgb) -> int:
        return int(np.all(drawn == np.asarray(rgb[:3], dtype=np.uint8), axis=1).sum())

    rows = ['<div class="ocl-head">Structure: viewpoints that see a face</div>']
    names = ["0: not seen", "1", "2", "3", "4", f"{len(COVERAGE_COLORS) - 1} or more"]
    for k, (rgb, name) in enumerate(zip(COVERAGE_COLORS, names)):
        rows.append(swatch(rgb, f"coverage-{k}", f"{name} ({n_drawn(rgb)} faces)"))
    rows.append(
        swatch(
            NO_POINT_COLOR, "no-points", f"no inspection point ({n_drawn(NO_POINT_COLOR)} faces)"
        )
    )
    bases = plan.get("bases") or []
    rows.append(
        f'<div class="ocl-head">Bases ({len(bases)}): disc on the floor, white bar its heading; '
        "camera frusta and links in their base's colour</div>"
    )
    cells = []
    for k, b in enumerate(bases):
        n = len(b.get("viewpoints", []))
        hexa = "#" + "".join(f"{int(c):02x}" for c in base_color(k))
        cells.append(
            f'<span class="ocl-base" data-base="{k}" title="base {k}: {n} viewpoints">'
            f'<span class="ocl-sw" style="background:{hexa}"></span>{k}</span>'
        )
    rows.append(f'<div class="ocl-bases">{"".join(cells)}</div>')
    rows.append(swatch((40, 40, 40), "route", "route between the bases"))
    rows.append(swatch((190, 190, 190), "grid", "floor grid, 1 m"))
    if meta.get("faces_in_mesh", 0) > meta.get("faces_drawn", 0):
        rows.append(
            f'<div class="ocl-note">{meta["faces_drawn"]} of {meta["faces_in_mesh"]} faces drawn '
            "(decimated for display: a drawn face shows its least-seen part)</div>"
        )
    style = (
        "<style>#optcover-legend{position:fixed;top:10px;left:10px;z-index:10;"
        f"max-width:calc({100 * LEGEND_SPACE:g}vw - 30px);"
        "max-height:calc(100% - 40px);overflow:auto;background:rgba(255,255,255,.93);"
        "border:1px solid #999;border-radius:4px;padding:6px 9px;font:12px/1.45 sans-serif;"
        "color:#222}#optcover-legend .ocl-head{font-weight:bold;margin-top:4px}"
        ".ocl-sw{display:inline-block;width:14px;height:11px;margin-right:5px;"
        "border:1px solid #555;vertical-align:-1px}.ocl-base{display:inline-block;margin-right:7px;"
        "white-space:nowrap}.ocl-note{margin-top:4px;color:#555}</style>"
    )
    return f'{style}<div id="optcover-legend">{"".join(rows)}</div>'


_REMOTE = re.compile(
    r"""(?:\bsrc\s*=\s*["']?|\bhref\s*=\s*["']?|\bimport\s*\(\s*["']|\bfrom\s+["']|"""
    r"""\bfetch\s*\(\s*["']|@import\s+(?:url\()?["']?|\burl\(\s*["']?)\s*(?:https?:)?//""",
    re.IGNORECASE,
)


def remote_references(html: str) -> list[str]:
    """Places where ``html`` would load something from the network (src/href/import/fetch/url).

    Parameters
    ----------
    html : str

    Returns
    -------
    list of str
        A short excerpt around each reference; empty when the page is self-contained.
    """
    return [html[max(m.start() - 20, 0) : m.end() + 60] for m in _REMOTE.finditer(html)]
