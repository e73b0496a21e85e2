// Pointer interactions on a SceneView: draw a box by dragging, move it by its body, resize it
// by its handles, move the agent marker. Edits are previewed live and reported once, on
// release, through onCommit(objects, agent) so that one drag is one undo step.

const MIN_PX = 4; // a shorter drag is a click, not a box

const clamp = (v, lo, hi) => Math.min(hi, Math.max(lo, v));

/** Keep a normalized box inside the image with a positive size. */
export function clampBox([x, y, w, h]) {
  const minSize = 0.005;
  w = clamp(w, minSize, 1);
  h = clamp(h, minSize, 1);
  x = clamp(x, 0, 1 - w);
  y = clamp(y, 0, 1 - h);
  const r = (v) => Math.round(v * 10000) / 10000;
  return [r(x), r(y), r(w), r(h)];
}

export class BoxEditor {
  /**
   * view: SceneView (editable). hooks: getState() -> {objects, agent}; onSelect(i);
   * onCommit({objects, agent}); newBox(bbox) -> object | null (decides the class);
   * mode() -> "select" | "draw" | "agent".
   */
  constructor(view, hooks) {
    this.view = view;
    this.hooks = hooks;
    this.drag = null;
    const svgEl = view.root;
    svgEl.addEventListener("pointerdown", (e) => this.down(e));
    svgEl.addEventListener("pointermove", (e) => this.move(e));
    svgEl.addEventListener("pointerup", (e) => this.up(e));
    svgEl.addEventListener("pointercancel", () => this.cancel());
  }

  down(e) {
    if (e.button !== 0) return;
    const p = this.view.toNorm(e.clientX, e.clientY);
    const state = this.hooks.getState();
    const mode = this.hooks.mode();
    const handle = e.target.closest?.("[data-handle]");
    const boxG = e.target.closest?.("g.box");
    const agentG = e.target.closest?.("[data-agent]");
    const objects = state.objects.map((o) => ({ ...o, bbox: [...o.bbox] }));
    const base = { start: p, objects, agent: { ...state.agent }, moved: false };
    if (mode === "agent" || (agentG && mode !== "draw")) {
      this.drag = { ...base, kind: "agent" };
      this.drag.agent = { x: clamp(p.x, 0, 1), y: clamp(p.y, 0, 1) };
      this.drag.moved = true;
      this.preview();
    } else if (handle && boxG && mode !== "draw") {
      const i = Number(boxG.dataset.index);
      this.drag = { ...base, kind: "resize", index: i, handle: handle.dataset.handle };
      this.drag.orig = [...objects[i].bbox];
    } else if (boxG && mode !== "draw") {
      const i = Number(boxG.dataset.index);
      this.hooks.onSelect(i);
      this.drag = { ...base, kind: "move", index: i, orig: [...objects[i].bbox] };
    } else {
      this.drag = { ...base, kind: "draw" };
    }
    this.view.root.setPointerCapture?.(e.pointerId);
    e.preventDefault();
  }

  move(e) {
    const d = this.drag;
    if (!d) return;
    const p = this.view.toNorm(e.clientX, e.clientY);
    const dx = p.x - d.start.x;
    const dy = p.y - d.start.y;
    const farEnough =
      Math.abs(dx * this.view.W) >= MIN_PX || Math.abs(dy * this.view.H) >= MIN_PX;
    if (!d.moved && !farEnough) return;
    d.moved = true;
    if (d.kind === "agent") {
      d.agent = { x: round(clamp(p.x, 0, 1)), y: round(clamp(p.y, 0, 1)) };
    } else if (d.kind === "move") {
      const [x, y, w, h] = d.orig;
      d.objects[d.index].bbox = clampBox([x + dx, y + dy, w, h]);
    } else if (d.kind === "resize") {
      d.objects[d.index].bbox = resize(d.orig, d.handle, dx, dy);
    } else if (d.kind === "draw") {
      const x0 = clamp(Math.min(d.start.x, p.x), 0, 1);
      const y0 = clamp(Math.min(d.start.y, p.y), 0, 1);
      const x1 = clamp(Math.max(d.start.x, p.x), 0, 1);
      const y1 = clamp(Math.max(d.start.y, p.y), 0, 1);
      d.rubber = [x0, y0, x1 - x0, y1 - y0];
    }
    this.preview();
  }

  up() {
    const d = this.drag;
    this.drag = null;
    this.view.overlay.replaceChildren();
    if (!d) return;
    if (!d.moved) {
      if (d.kind === "draw") this.hooks.onSelect(-1);
      return;
    }
    if (d.kind === "draw") {
      if (!d.rubber) return;
      const obj = this.hooks.newBox(clampBox(d.rubber));
      if (!obj) {
        this.restore();
        return;
      }
      d.objects.push(obj);
      this.hooks.onCommit({ objects: d.objects, agent: d.agent }, d.objects.length - 1);
      return;
    }
    this.hooks.onCommit({ objects: d.objects, agent: d.agent }, d.index ?? null);
  }

  cancel() {
    this.drag = null;
    this.view.overlay.replaceChildren();
    this.restore();
  }

  restore() {
    const s = this.hooks.getState();
    this.view.setScene(s.objects, s.agent);
  }

  preview() {
    const d = this.drag;
    if (d.kind === "draw") {
      this.view.overlay.replaceChildren();
      if (d.rubber) {
        const [x, y, w, h] = d.rubber;
        const r = document.createElementNS("http://www.w3.org/2000/svg", "rect");
        r.setAttribute("class", "rubber");
        r.setAttribute("x", x * this.view.W);
        r.setAttribute("y", y * this.view.H);
        r.setAttribute("width", w * this.view.W);
        r.setAttribute("height", h * this.view.H);
        this.view.overlay.append(r);
      }
      return;
    }
    this.view.setScene(d.objects, d.agent);
  }
}

const round = (v) => Math.round(v * 10000) / 10000;

/** Resize a box by one of its 8 handles; dragging past the opposite edge flips it. */
export function resize([x, y, w, h], handle, dx, dy) {
  let x0 = x;
  let y0 = y;
  let x1 = x + w;
  let y1 = y + h;
  if (handle.includes("w")) x0 += dx;
  if (handle.includes("e")) x1 += dx;
  if (handle.includes("n")) y0 += dy;
  if (handle.includes("s")) y1 += dy;
  const nx0 = clamp(Math.min(x0, x1), 0, 1);
  const nx1 = clamp(Math.max(x0, x1), 0, 1);
  const ny0 = clamp(Math.min(y0, y1), 0, 1);
  const ny1 = clamp(Math.max(y0, y1), 0, 1);
  return clampBox([nx0, ny0, nx1 - nx0, ny1 - ny0]);
}
