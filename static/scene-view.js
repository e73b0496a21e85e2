// A scene drawn as SVG over its image: boxes with class names and states, the agent marker,
// and optionally a plan traced step by step (the agent's moves as numbered arrows, every
// other step as a numbered badge on its object). Coordinates are the spec's: bbox
// [x, y, w, h] normalized to the image, origin top-left.

import { svg, title } from "./ui.js";

// Distinct, colour-blind-friendly hues, one per scene class in canonical order.
const PALETTE = [
  "#2f6fde", "#e8590c", "#2b9348", "#c2255c", "#7048e8", "#0c8599",
  "#d9480f", "#5c940d", "#a61e4d", "#1864ab", "#862e9c", "#495057",
];

export function classColor(classes, name) {
  const i = classes.indexOf(name);
  return PALETTE[(i < 0 ? classes.length : i) % PALETTE.length];
}

/** Non-default attribute states of an object, as "content: water" strings. */
export function stateText(obj, classAttrs) {
  const specs = classAttrs?.[obj.class] || {};
  const parts = [];
  for (const [key, values] of Object.entries(specs)) {
    const v = obj.attributes?.[key] ?? values[0];
    parts.push(v === values[0] ? null : `${key}: ${v}`);
  }
  return parts.filter(Boolean).join(", ");
}

export class SceneView {
  /**
   * container: an element to fill. opts: width, height (image pixels), imageUrl,
   * classes (canonical order), classAttrs ({class: {attr: [values]}}), label ("Scene 12").
   */
  constructor(container, opts) {
    this.opts = opts;
    this.W = opts.width || 640;
    this.H = opts.height || 480;
    this.root = svg("svg", {
      class: "scene-svg",
      viewBox: `0 0 ${this.W} ${this.H}`,
      preserveAspectRatio: "xMidYMid meet",
      role: "img",
      "aria-label": opts.label || "Scene image with its objects",
    });
    this.bg = svg("rect", { class: "scene-bg", width: this.W, height: this.H });
    this.root.append(this.bg);
    if (opts.imageUrl) {
      this.image = svg("image", {
        href: opts.imageUrl,
        width: this.W,
        height: this.H,
        preserveAspectRatio: "none",
      });
      this.root.append(this.image);
    }
    this.boxLayer = svg("g", { class: "boxes" });
    this.planLayer = svg("g", { class: "plan-layer" });
    this.agentLayer = svg("g", { class: "agent-layer" });
    this.overlay = svg("g", { class: "overlay" });
    this.root.append(this.boxLayer, this.planLayer, this.agentLayer, this.overlay);
    container.append(this.root);
    this.objects = [];
    this.agent = { x: 0.5, y: 1.0 };
    this.selected = -1;
    this.plan = null;
  }

  px(o) {
    const [x, y, w, h] = o.bbox;
    return { x: x * this.W, y: y * this.H, w: w * this.W, h: h * this.H };
  }

  center(name) {
    const o = this.objects.find((ob) => ob.class === name);
    if (!o) return null;
    const b = this.px(o);
    return { x: b.x + b.w / 2, y: b.y + b.h / 2, box: b };
  }

  /** Client (mouse) coordinates -> normalized image coordinates. */
  toNorm(clientX, clientY) {
    const pt = this.root.createSVGPoint();
    pt.x = clientX;
    pt.y = clientY;
    const p = pt.matrixTransform(this.root.getScreenCTM().inverse());
    return { x: p.x / this.W, y: p.y / this.H };
  }

  setScene(objects, agent) {
    this.objects = objects || [];
    this.agent = agent || { x: 0.5, y: 1.0 };
    this.drawBoxes();
    this.drawAgent();
    if (this.plan) this.drawPlan();
  }

  setSelected(i) {
    this.selected = i;
    this.drawBoxes();
  }

  drawBoxes() {
    const { classes = [], classAttrs = {} } = this.opts;
    this.boxLayer.replaceChildren();
    const measured = [];
    this.objects.forEach((o, i) => {
      const b = this.px(o);
      const color = classColor(classes, o.class);
      const sel = i === this.selected;
      const g = svg("g", {
        class: `box${sel ? " selected" : ""}`,
        "data-index": i,
        "data-class": o.class,
        style: `--c:${color}`,
      });
      g.append(svg("rect", { class: "box-rect", x: b.x, y: b.y, width: b.w, height: b.h }));
      const states = stateText(o, classAttrs);
      const text = states ? `${title(o.class)} · ${states}` : title(o.class);
      const ty = b.y >= 18 ? b.y - 18 : b.y;
      const tag = svg("rect", { class: "box-tag", x: b.x, y: ty, width: 8 + text.length * 7, height: 18, rx: 3 });
      const label = svg("text", { class: "box-tag-text", x: b.x + 4, y: ty + 13 }, text);
      g.append(tag, label);
      measured.push([tag, label]);
      if (sel && this.opts.editable) {
        for (const [hx, hy, name] of handlePoints(b)) {
          g.append(
            svg("rect", {
              class: "handle",
              "data-handle": name,
              x: hx - 5,
              y: hy - 5,
              width: 10,
              height: 10,
            }),
          );
        }
      }
      this.boxLayer.append(g);
    });
    // Fit each tag to its text as the browser sets it (fonts differ between machines).
    for (const [tag, label] of measured) {
      const w = label.getComputedTextLength?.();
      if (!w) continue;
      tag.setAttribute("width", w + 8);
      // A box at the right edge keeps its tag inside the image.
      const x = Number(tag.getAttribute("x"));
      if (x + w + 8 > this.W) {
        const nx = Math.max(0, this.W - w - 8);
        tag.setAttribute("x", nx);
        label.setAttribute("x", nx + 4);
      }
    }
  }

  drawAgent() {
    const ax = this.agent.x * this.W;
    const ay = this.agent.y * this.H;
    // Keep the marker visible at the image border (its default is the bottom edge).
    const cy = Math.min(ay, this.H - 12);
    this.agentLayer.replaceChildren(
      svg(
        "g",
        { class: "agent", transform: `translate(${ax},${cy})`, "data-agent": "1" },
        svg("circle", { r: 11 }),
        svg("path", { d: "M-5,3 L0,-6 L5,3 Z" }),
        svg("title", {}, `agent at (${this.agent.x.toFixed(2)}, ${this.agent.y.toFixed(2)})`),
      ),
    );
  }

  /**
   * steps: [{action, object, p?}]. upTo: draw only the first `upTo` steps (the step-by-step
   * views); current: the step to emphasise (1-based).
   */
  setPlan(steps, { upTo = Infinity, current = null } = {}) {
    this.plan = { steps: steps || [], upTo, current };
    this.drawPlan();
  }

  drawPlan() {
    this.planLayer.replaceChildren();
    if (!this.plan) return;
    const { steps, upTo, current } = this.plan;
    let pos = { x: this.agent.x * this.W, y: Math.min(this.agent.y * this.H, this.H - 12) };
    const badges = new Map(); // object -> step numbers
    steps.slice(0, upTo).forEach((s, i) => {
      const n = i + 1;
      if (s.action === "task_fail") {
        this.planLayer.append(
          svg(
            "g",
            { class: "plan-fail" },
            svg("rect", { x: 0, y: 0, width: this.W, height: 34 }),
            svg("text", { x: this.W / 2, y: 23, "text-anchor": "middle" }, "task_fail: infeasible"),
          ),
        );
        return;
      }
      const target = this.center(s.object) || (s.object === "water" ? this.center("cup") : null);
      if (s.action === "move_to" && target) {
        const cls = `plan-move${current === n ? " current" : ""}`;
        this.planLayer.append(
          svg("line", {
            class: cls,
            x1: pos.x,
            y1: pos.y,
            x2: target.x,
            y2: target.y,
            "marker-end": "url(#arrow)",
          }),
        );
        pos = { x: target.x, y: target.y };
      }
      if (target) {
        // pour_away(water) happens at the cup: one badge per box.
        const at = this.center(s.object) ? s.object : "cup";
        const list = badges.get(at) || [];
        list.push(n);
        badges.set(at, list);
      }
    });
    for (const [obj, nums] of badges) {
      const t = this.center(obj) || this.center("cup");
      if (!t) continue;
      const text = nums.length > 4 ? `${nums[0]}…${nums[nums.length - 1]}` : nums.join(",");
      const hasCurrent = current !== null && nums.includes(current);
      const label = svg("text", { x: 0, y: 5, "text-anchor": "middle" }, text);
      const pill = svg("rect", { x: -12, y: -10, width: 24, height: 20, rx: 10 });
      const badge = svg(
        "g",
        {
          class: `plan-badge${hasCurrent ? " current" : ""}`,
          transform: `translate(${t.box.x + t.box.w},${t.box.y + t.box.h - 10})`,
        },
        pill,
        label,
      );
      this.planLayer.append(badge);
      // The pill fits its text as set, and stays inside the image.
      const w = Math.max(20, (label.getComputedTextLength?.() || text.length * 7) + 12);
      pill.setAttribute("x", -w / 2);
      pill.setAttribute("width", w);
      const cx = Math.min(Math.max(t.box.x + t.box.w - w / 2, w / 2), this.W - w / 2);
      badge.setAttribute("transform", `translate(${cx},${t.box.y + t.box.h - 10})`);
    }
    if (!this.root.querySelector("defs")) {
      this.root.prepend(
        svg(
          "defs",
          {},
          svg(
            "marker",
            {
              id: "arrow",
              viewBox: "0 0 10 10",
              refX: 9,
              refY: 5,
              markerWidth: 7,
              markerHeight: 7,
              orient: "auto-start-reverse",
            },
            svg("path", { d: "M0,0 L10,5 L0,10 z", class: "arrow-head" }),
          ),
        ),
      );
    }
  }
}

export function handlePoints(b) {
  const { x, y, w, h } = b;
  return [
    [x, y, "nw"],
    [x + w / 2, y, "n"],
    [x + w, y, "ne"],
    [x + w, y + h / 2, "e"],
    [x + w, y + h, "se"],
    [x + w / 2, y + h, "s"],
    [x, y + h, "sw"],
    [x, y + h / 2, "w"],
  ];
}
