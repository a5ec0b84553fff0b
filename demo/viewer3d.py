"""The demo's 3D view: the dance's skeleton drawn on a 2D ``<canvas>`` in the page, with orbiting.

Gradio's ``Model3D`` (babylon.js on WebGL) left its box empty in every generation in headless
Chromium, and needs WebGL where a Space's visitors may have none. This view needs neither: the
joint positions travel to the page as a compact text (:func:`motion_payload`), and a small script
(:data:`VIEWER_JS`, run once by ``gr.HTML(js_on_load=...)``) projects the skeleton with a
perspective camera and draws it with the canvas 2D API on every animation frame. It plays in step
with the dance video while the video plays (and loops on its own otherwise); dragging orbits the
camera, the wheel zooms. The animated glTF (``.glb``) stays among the downloads for 3D tools.

Payload format: ``"<fps>|<frames>|x,y,z,x,y,z,..."`` with the 24 SMPL joints of every frame in
centimetres (whole numbers): digits, signs, commas and bars only, so it survives any HTML
escaping of the template's attribute.
"""

from __future__ import annotations

import numpy as np

from justlmd.lmd_dataset.core.skeleton import NUM_JOINTS, PARENTS

__all__ = ["VIEWER_CSS", "VIEWER_JS", "VIEWER_TEMPLATE", "motion_payload", "parse_payload"]

#: The component's HTML; ``${value}`` is the payload ("" before the first dance).
VIEWER_TEMPLATE = (
    '<div class="jl3d-wrap"><canvas class="jl3d" data-motion="${value}"></canvas>'
    '<div class="jl3d-hint">drag to orbit · wheel to zoom</div></div>'
)

VIEWER_CSS = """
.jl3d-wrap {position: relative; width: 100%;}
canvas.jl3d {width: 100%; height: 330px; display: block; border-radius: 8px; cursor: grab;
             touch-action: none; background: #1f2129;}
.jl3d-hint {position: absolute; left: 10px; bottom: 6px; font-size: 11px; color: #aab0c0;
            pointer-events: none;}
"""

_LEFT = [j for j in range(NUM_JOINTS) if j in (1, 4, 7, 10, 13, 16, 18, 20, 22)]
_RIGHT = [j for j in range(NUM_JOINTS) if j in (2, 5, 8, 11, 14, 17, 19, 21, 23)]

# Runs once per page with `element` = the component's root (it persists while the template inside
# is re-rendered for each new dance, so the canvas is looked up again every frame).
VIEWER_JS = (
    """
const PARENTS = @PARENTS@, LEFT = new Set(@LEFT@), RIGHT = new Set(@RIGHT@), J = @J@;
const BG = "#1f2129";
const st = {raw: null, fps: 30, T: 0, pos: null, c: [0, 0.9, 0], yaw: 0.7, pitch: 0.22, dist: 4.2,
            t0: performance.now(), drag: null};
function parse(raw) {
  const parts = (raw || "").split("|");
  if (parts.length !== 3) { st.T = 0; st.pos = null; return; }
  const fps = Number(parts[0]), T = Number(parts[1]);
  const pos = Float32Array.from(parts[2].split(","), (v) => Number(v) / 100);
  if (!(fps > 0) || !(T > 0) || pos.length !== T * J * 3) { st.T = 0; st.pos = null; return; }
  let cx = 0, cz = 0;
  for (let k = 0; k < T; k++) { cx += pos[k * J * 3]; cz += pos[k * J * 3 + 2]; }
  st.fps = fps; st.T = T; st.pos = pos; st.c = [cx / T, 0.9, cz / T]; st.t0 = performance.now();
}
function project(W, H, x, y, z) {
  const dx = x - st.c[0], dy = y - st.c[1], dz = z - st.c[2];
  const cy = Math.cos(st.yaw), sy = Math.sin(st.yaw), cp = Math.cos(st.pitch), sp = Math.sin(st.pitch);
  const X = cy * dx - sy * dz, Z0 = sy * dx + cy * dz;
  const Y = cp * dy - sp * Z0, Z = sp * dy + cp * Z0;
  const depth = Math.max(0.1, st.dist - Z), f = 1.15 * H;
  return [W / 2 + f * X / depth, H / 2 - f * Y / depth];
}
function frameIndex() {
  const video = document.querySelector("#jl-video video");
  if (video && video.currentSrc && video.duration > 0 && !video.paused) {
    return Math.min(st.T - 1, Math.max(0, Math.floor(video.currentTime * st.fps)));
  }
  if (video && video.currentSrc && video.duration > 0 && video.currentTime > 0 && !video.ended) {
    return Math.min(st.T - 1, Math.floor(video.currentTime * st.fps));  // paused: hold its frame
  }
  return Math.floor(((performance.now() - st.t0) / 1000) * st.fps) % st.T;
}
function draw() {
  if (!element.isConnected) return;
  const canvas = element.querySelector("canvas.jl3d");
  if (canvas) {
    const raw = canvas.getAttribute("data-motion");
    if (raw !== st.raw) { st.raw = raw; parse(raw); }
    const dpr = window.devicePixelRatio || 1;
    const W = Math.max(1, Math.round(canvas.clientWidth * dpr)), H = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== W || canvas.height !== H) { canvas.width = W; canvas.height = H; }
    const g = canvas.getContext("2d");
    g.fillStyle = BG; g.fillRect(0, 0, W, H);
    g.lineWidth = Math.max(1, dpr); g.strokeStyle = "#3a3f4f";
    for (let i = -4; i <= 4; i++) {
      const a = project(W, H, st.c[0] + i * 0.5, 0, st.c[2] - 2), b = project(W, H, st.c[0] + i * 0.5, 0, st.c[2] + 2);
      const c = project(W, H, st.c[0] - 2, 0, st.c[2] + i * 0.5), d = project(W, H, st.c[0] + 2, 0, st.c[2] + i * 0.5);
      g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.moveTo(c[0], c[1]); g.lineTo(d[0], d[1]); g.stroke();
    }
    if (st.pos) {
      const k = frameIndex(), o = k * J * 3, p = [];
      for (let j = 0; j < J; j++) p.push(project(W, H, st.pos[o + 3 * j], st.pos[o + 3 * j + 1], st.pos[o + 3 * j + 2]));
      g.lineCap = "round"; g.lineWidth = 5 * dpr;
      for (let j = 1; j < J; j++) {
        g.strokeStyle = LEFT.has(j) ? "#60a5fa" : RIGHT.has(j) ? "#fb923c" : "#e5e7eb";
        g.beginPath(); g.moveTo(p[PARENTS[j]][0], p[PARENTS[j]][1]); g.lineTo(p[j][0], p[j][1]); g.stroke();
      }
      g.fillStyle = "#e5e7eb"; g.beginPath(); g.arc(p[15][0], p[15][1], 9 * dpr, 0, 2 * Math.PI); g.fill();
      g.fillStyle = "#aab0c0"; g.font = `${11 * dpr}px sans-serif`;
      g.fillText(`frame ${k + 1}/${st.T}`, 10 * dpr, 16 * dpr);
    } else {
      g.fillStyle = "#aab0c0"; g.font = `${13 * dpr}px sans-serif`;
      g.fillText("The dancer appears here after Generate.", 14 * dpr, 24 * dpr);
    }
  }
  requestAnimationFrame(draw);
}
element.addEventListener("pointerdown", (e) => { st.drag = [e.clientX, e.clientY]; });
window.addEventListener("pointerup", () => { st.drag = null; });
window.addEventListener("pointermove", (e) => {
  if (!st.drag) return;
  st.yaw += (e.clientX - st.drag[0]) * 0.01;
  st.pitch = Math.max(-0.2, Math.min(1.3, st.pitch + (e.clientY - st.drag[1]) * 0.01));
  st.drag = [e.clientX, e.clientY];
});
element.addEventListener("wheel", (e) => {
  e.preventDefault(); st.dist = Math.max(1.5, Math.min(12, st.dist * Math.exp(e.deltaY * 0.001)));
}, {passive: false});
requestAnimationFrame(draw);
""".replace("@PARENTS@", str(list(PARENTS)))
    .replace("@LEFT@", str(_LEFT))
    .replace("@RIGHT@", str(_RIGHT))
    .replace("@J@", str(NUM_JOINTS))
)


def motion_payload(joints: np.ndarray, fps: float) -> str:
    """The viewer's text for joint positions ``(T, 24, 3)`` in metres (y-up) at ``fps``.

    Raises:
        ValueError: not ``(T, 24, 3)`` with T >= 1, or non-finite positions.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or joints.shape[0] < 1:
        raise ValueError(f"joints must be (T, {NUM_JOINTS}, 3) with T >= 1, got {joints.shape}")
    if not np.isfinite(joints).all():
        raise ValueError("joints must be finite")
    cm = np.rint(joints * 100.0).astype(np.int64).ravel()
    return f"{fps:g}|{joints.shape[0]}|" + ",".join(map(str, cm.tolist()))


def parse_payload(text: str) -> tuple[float, np.ndarray]:
    """``(fps, joints (T, 24, 3) metres)`` from :func:`motion_payload`'s text (what the page reads)."""
    fps, frames, numbers = text.split("|")
    values = np.array([int(v) for v in numbers.split(",")], dtype=np.float64) / 100.0
    return float(fps), values.reshape(int(frames), NUM_JOINTS, 3)
