"""The mission player of ``scene.html``: the robot's shapes added to the three.js scene, moved
frame by frame, with a play/pause button, a time slider (seconds of the mission), a speed choice
and a readout of the time and of what the robot is doing.

:func:`player_html` is the HTML put at the end of the page's body: a bar ``#optcover-player``
(``#optcover-play``, ``#optcover-time``, ``#optcover-speed``, ``#optcover-clock``), the frames of
:class:`optcover.outputs.scene_robot.RobotFrames` as JSON in ``<script type="application/json"
id="optcover-mission-data">`` and the script. The script waits for the viewer's ``scene`` and
``camera`` (the GLB loads asynchronously), adds a group ``robot`` (one child ``robot_body_{k}``
per body, rotated like the GLB from the plan's z up to three.js's y up) and draws a frame with the
viewer's ``render()``; while playing, ``requestAnimationFrame`` advances the mission time by the
wall time elapsed times the speed, the pose interpolated between the two frames around it
(positions linearly, orientations by slerp). Its state is ``window.optcoverMission`` (``ready``,
``playing``, ``time``, ``frame``, ``frames``, ``duration``, ``speed``, ``drawn``: frames drawn).
"""

from __future__ import annotations

import json

__all__ = ["DATA_MARKER", "player_html"]

#: Where the page takes the frames' JSON (filled in after the page's network check: data only).
DATA_MARKER = "$OPTCOVER_MISSION_JSON"

ROBOT_COLOR = "0x4a5262"
"""Colour of the robot's shapes (a neutral grey-blue: no coverage or base colour)."""

_STYLE = (
    "<style>#optcover-player{position:fixed;bottom:10px;right:10px;left:calc(30vw + 10px);"
    "z-index:10;display:flex;align-items:center;gap:8px;background:rgba(255,255,255,.93);"
    "border:1px solid #999;border-radius:4px;padding:5px 9px;font:12px/1.4 sans-serif;"
    "color:#222}#optcover-player input[type=range]{flex:1;min-width:80px}"
    "#optcover-play{width:64px}#optcover-clock{white-space:nowrap;width:31em;overflow:hidden;"
    "font-variant-numeric:tabular-nums}</style>"
)

_BAR = (
    '<div id="optcover-player"><button id="optcover-play" type="button" disabled>Play</button>'
    '<input id="optcover-time" type="range" min="0" max="{duration}" step="{step}" value="0" '
    'title="mission time, seconds">'
    '<select id="optcover-speed" title="playback speed">{speeds}</select>'
    '<span id="optcover-clock">loading the robot</span></div>'
)

SPEEDS = (1, 2, 5, 10, 20, 50)
"""Playback speeds offered (times real time)."""

_SCRIPT = """<script>(function () {
"use strict";
const M = JSON.parse(document.getElementById("optcover-mission-data").textContent);
const S = window.optcoverMission = {ready: false, playing: false, time: 0, frame: 0,
  frames: M.frames, duration: M.duration, speed: __SPEED__, drawn: 0};
const play = document.getElementById("optcover-play");
const slider = document.getElementById("optcover-time");
const speed = document.getElementById("optcover-speed");
const clock = document.getElementById("optcover-clock");
function decode(packed) {
  const bin = atob(packed.base64), bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  const kind = {"<f4": Float32Array, "<u4": Uint32Array}[packed.dtype];
  return new kind(bytes.buffer);
}
const poses = decode(M.poses), nb = M.bodies.length;
let bodies = [], last = null;
const qa = new THREE.Quaternion(), qb = new THREE.Quaternion();
function geometry(s) {
  let g;
  if (s.kind === "box") g = new THREE.BoxGeometry(s.size[0], s.size[1], s.size[2]);
  else if (s.kind === "cylinder") {
    g = new THREE.CylinderGeometry(s.size[0], s.size[0], s.size[1], 24);
    g.rotateX(Math.PI / 2);  /* three.js's cylinder stands on y, the URDF's on z */
  } else if (s.kind === "sphere") g = new THREE.SphereGeometry(s.size[0], 20, 14);
  else {
    g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(decode(s.vertices), 3));
    g.setIndex(new THREE.BufferAttribute(decode(s.faces), 1));
    g.computeVertexNormals();
  }
  return g;
}
function build() {
  const robot = new THREE.Group();
  robot.name = "robot";
  robot.rotation.x = -Math.PI / 2;  /* the plan's z up is three.js's y up, as in the GLB */
  const material = new THREE.MeshLambertMaterial({color: __COLOR__});
  M.bodies.forEach(function (shapes, k) {
    const body = new THREE.Group();
    body.name = "robot_body_" + k;
    shapes.forEach(function (s) {
      const mesh = new THREE.Mesh(geometry(s), material);
      mesh.name = s.link;
      mesh.applyMatrix4(new THREE.Matrix4().fromArray(s.origin));
      body.add(mesh);
    });
    robot.add(body);
    bodies.push(body);
  });
  scene.add(robot);
}
function phase(t) {
  for (let i = 0; i < M.stops.length; i++) {
    const s = M.stops[i];
    if (t > s.end && i + 1 < M.stops.length) continue;
    const head = "stop " + (i + 1) + "/" + M.stops.length + " (base " + s.base + "): ";
    if (t < s.arrive) return head + "driving";
    if (t < s.arm_start) return head + "settling";
    for (let j = s.captures.length - 1; j >= 0; j--) {
      if (t >= s.captures[j] && t <= s.captures[j] + s.dwell)
        return head + "capturing view " + s.views[j];
    }
    return head + "arm moving";
  }
  return "";
}
function show(t) {
  t = Math.min(Math.max(t, 0), M.duration);
  const a = M.dt > 0 ? t / M.dt : 0;
  const i = Math.min(Math.floor(a), M.frames - 1), j = Math.min(i + 1, M.frames - 1);
  const f = Math.min(Math.max(a - i, 0), 1);
  for (let k = 0; k < nb; k++) {
    const p = 7 * (i * nb + k), r = 7 * (j * nb + k), body = bodies[k];
    body.position.set(poses[p] + f * (poses[r] - poses[p]),
                      poses[p + 1] + f * (poses[r + 1] - poses[p + 1]),
                      poses[p + 2] + f * (poses[r + 2] - poses[p + 2]));
    qa.set(poses[p + 3], poses[p + 4], poses[p + 5], poses[p + 6]);
    qb.set(poses[r + 3], poses[r + 4], poses[r + 5], poses[r + 6]);
    body.quaternion.copy(qa).slerp(qb, f);
  }
  S.time = t;
  S.frame = f < 0.5 ? i : j;
  S.drawn += 1;
  slider.value = t;
  clock.textContent = "t = " + t.toFixed(1) + " / " + M.duration.toFixed(1) + " s, frame " +
    S.frame + " of " + M.frames + "; " + phase(t);
  render();
}
function tick(now) {
  if (!S.playing) return;
  if (last !== null) {
    const t = S.time + (now - last) / 1000 * S.speed;
    if (t >= M.duration) { show(M.duration); pause(); return; }
    show(t);
  }
  last = now;
  requestAnimationFrame(tick);
}
function start() {
  if (S.time >= M.duration) S.time = 0;
  S.playing = true; last = null; play.textContent = "Pause";
  requestAnimationFrame(tick);
}
function pause() { S.playing = false; last = null; play.textContent = "Play"; }
function ready() {
  if (typeof camera === "undefined" || !camera || typeof scene === "undefined" || !scene) {
    setTimeout(ready, 50);
    return;
  }
  build();
  play.disabled = false;
  play.addEventListener("click", function () { if (S.playing) pause(); else start(); });
  slider.addEventListener("input", function () { show(parseFloat(slider.value)); });
  speed.addEventListener("change", function () { S.speed = parseFloat(speed.value); });
  show(0);
  S.ready = true;
}
ready();
})();</script>"""


def player_html(frames, speed: int = 5) -> str:
    """The player's HTML (see the module docstring) with :data:`DATA_MARKER` where the frames'
    JSON goes (``json.dumps(frames.to_json())``, inserted by the caller after its checks).

    Parameters
    ----------
    frames : optcover.outputs.scene_robot.RobotFrames
    speed : int
        The playback speed selected at first (one of :data:`SPEEDS`).
    """
    duration = float(frames.times[-1])
    options = "".join(
        f'<option value="{s}"{" selected" if s == speed else ""}>{s}x</option>' for s in SPEEDS
    )
    bar = _BAR.format(
        duration=f"{duration:.6g}", step=f"{max(frames.dt, 1e-3):.6g}", speeds=options
    )
    script = _SCRIPT.replace("__SPEED__", json.dumps(speed)).replace("__COLOR__", ROBOT_COLOR)
    data = f'<script type="application/json" id="optcover-mission-data">{DATA_MARKER}</script>'
    return _STYLE + bar + data + script
