// And-or graphs in the browser: the parse walk of docs/architecture.md (choices are branch
// indices, one per visited or-node, depth-first left to right, root first), a tree layout,
// and an SVG drawing where the or-nodes of the current parse are numbered and unchosen
// branches fade. The walk runs here so that choosing a branch updates the plan instantly;
// the server validates the same choices again when they are saved.

import { svg, title } from "./ui.js";

const TYPES = { and: "and", or: "or", leaf: "leaf", terminal: "leaf", atomic: "leaf" };

function normAtomic(a) {
  if (!a) return null;
  if (typeof a === "string") {
    const m = /^\s*([\w-]+)\s*\(\s*([\w-]+)\s*\)\s*$/.exec(a);
    return m ? { action: m[1], object: m[2] } : { action: a, object: "" };
  }
  if (Array.isArray(a)) return { action: a[0], object: a[1] };
  return { action: a.action, object: a.object };
}

/** Accept the shapes the API may send ({nodes:[...]}, [...], children by index or id). */
export function normalizeAog(raw, orNodeLabels = {}) {
  const list = Array.isArray(raw) ? raw : (raw?.nodes ?? raw?.aog?.nodes ?? []);
  const byId = new Map(list.map((n, i) => [String(n.id ?? i), n.index ?? i]));
  const nodes = list.map((n, i) => {
    const type = TYPES[String(n.type || "").toLowerCase()] || (n.atomic ? "leaf" : "and");
    const children = (n.children || []).map((c) =>
      typeof c === "number" ? c : (byId.get(String(c)) ?? Number(c)),
    );
    return {
      index: n.index ?? i,
      id: String(n.id ?? i),
      type,
      children,
      atomic:
        type !== "leaf"
          ? null
          : n.action !== undefined && n.object !== undefined
            ? { action: n.action, object: n.object }
            : normAtomic(n.atomic ?? n.action ?? n.label),
      label: n.label ?? null,
    };
  });
  nodes.sort((a, b) => a.index - b.index);
  for (const n of nodes) {
    if (n.type === "or") n.label = orNodeLabels[n.index] ?? n.label ?? orLabel(nodes, n);
  }
  return { nodes, root: 0 };
}

// A readable name for an or-node when the API sends none: Reach(X) is the common macro.
function orLabel(nodes, n) {
  const [a, b] = n.children.map((c) => nodes[c]);
  if (a?.type === "leaf" && a.atomic && b && b.type === "and" && b.children.length === 0) {
    if (a.atomic.action === "move_to") return `Reach(${a.atomic.object})`;
    return `${a.atomic.action}(${a.atomic.object}) or nothing`;
  }
  if (n.index === 0) return "Task";
  return `or-node ${n.index}`;
}

export const isEpsilon = (n) => n.type === "and" && n.children.length === 0;

export function leafText(n) {
  if (isEpsilon(n)) return "ε";
  if (n.type !== "leaf" || !n.atomic) return "";
  return n.atomic.object ? `${n.atomic.action}(${n.atomic.object})` : n.atomic.action;
}

/**
 * Follow a (prefix of a) choice list. Returns or-nodes decided so far (in order), the next
 * or-node to decide (null when complete), the plan so far (leaf node indices), the kept
 * mask (unchosen branches of decided or-nodes are pruned), and an error for a bad list.
 */
export function walk(aog, choices) {
  const { nodes } = aog;
  const kept = new Array(nodes.length).fill(false);
  const orNodes = [];
  const plan = [];
  const chosenChild = new Map(); // or-node -> chosen child node index
  let next = null;
  let k = 0;
  let error = null;
  const keepAll = (i) => {
    kept[i] = true;
    for (const c of nodes[i].children) keepAll(c);
  };
  const visit = (i) => {
    const n = nodes[i];
    if (next !== null) {
      keepAll(i);
      return;
    }
    kept[i] = true;
    if (n.type === "leaf") {
      plan.push(i);
    } else if (n.type === "and") {
      for (const c of n.children) visit(c);
    } else if (k >= choices.length) {
      next = i;
      for (const c of n.children) keepAll(c);
    } else {
      const b = choices[k++];
      if (!Number.isInteger(b) || b < 0 || b >= n.children.length) {
        error = `or-node ${n.label}: branch ${b} is out of range 0..${n.children.length - 1}`;
        next = i;
        for (const c of n.children) keepAll(c);
        return;
      }
      orNodes.push(i);
      chosenChild.set(i, n.children[b]);
      visit(n.children[b]);
    }
  };
  if (nodes.length) visit(0);
  if (!error && next === null && k < choices.length) {
    error = `${choices.length - k} choice(s) more than the parse has or-nodes`;
  }
  return { orNodes, next, plan, kept, chosenChild, complete: next === null && !error, error };
}

/** The plan (atomic actions) of a walk. */
export const planOf = (aog, w) => w.plan.map((i) => aog.nodes[i].atomic);

/**
 * Simple tidy layout, depth to the right and leaves stacked in order (the order of the plan
 * reads top to bottom): each leaf takes a row; a parent sits midway between its first and
 * last child.
 */
export function layout(aog, { colWidth = 150, rowHeight = 22, pad = 24 } = {}) {
  const { nodes } = aog;
  const pos = new Array(nodes.length);
  let y = pad;
  let maxDepth = 0;
  let right = 0;
  const place = (i, depth) => {
    const n = nodes[i];
    maxDepth = Math.max(maxDepth, depth);
    if (!n.children.length) {
      // An ε branch does nothing: a thinner row keeps the graph compact.
      const h = isEpsilon(n) ? Math.round(rowHeight * 0.64) : rowHeight;
      pos[i] = { x: pad + depth * colWidth, y: y + h / 2, depth };
      y += h;
      right = Math.max(right, pos[i].x + 36 + leafText(n).length * 6.9); // box + step no.
      return;
    }
    for (const c of n.children) place(c, depth + 1);
    const ys = n.children.map((c) => pos[c].y);
    pos[i] = { x: pad + depth * colWidth, y: (Math.min(...ys) + Math.max(...ys)) / 2, depth };
  };
  if (nodes.length) place(0, 0);
  return { pos, width: Math.ceil(right + pad), height: Math.ceil(y + pad), rowHeight, colWidth };
}

/** An or-node's label as drawn: `O{open(tea_box) | ε}` reads better as `open(tea_box)?`. */
export function displayLabel(label) {
  const m = /^O\{\s*(.+?)\s*\|\s*ε\s*\}$/.exec(String(label || ""));
  return m ? `${m[1]}?` : String(label || "");
}

/**
 * Draw the AOG into an <svg>. opts: choices, pending (tentative branch for the next or-node),
 * suggestion (Map or-node -> {branch, p}), onChoose(orNode, branch), onSelectOrNode(orNode).
 */
export function drawAog(svgEl, aog, opts = {}) {
  const choices = opts.choices || [];
  const w = opts.walk || walk(aog, choices);
  const lay = opts.layout || layout(aog);
  const { nodes } = aog;
  svgEl.replaceChildren();
  svgEl.setAttribute("viewBox", `0 0 ${lay.width} ${lay.height}`);
  svgEl.setAttribute("width", lay.width);
  svgEl.setAttribute("height", lay.height);
  const orderOf = new Map(w.orNodes.map((n, i) => [n, i + 1]));
  const stepOf = new Map(w.plan.map((n, i) => [n, i + 1]));
  const onPath = new Set([...w.orNodes, ...w.plan]);
  // and-nodes on the path: every ancestor of a path node that is kept.
  const parent = new Array(nodes.length).fill(-1);
  for (const n of nodes) for (const c of n.children) parent[c] = n.index;
  for (const i of [...onPath]) {
    for (let p = parent[i]; p >= 0; p = parent[p]) onPath.add(p);
  }
  if (w.next !== null) for (let p = w.next; p >= 0; p = parent[p]) onPath.add(p);

  const edges = svg("g", { class: "aog-edges" });
  const nodeLayer = svg("g", { class: "aog-nodes" });
  for (const n of nodes) {
    const p = lay.pos[n.index];
    n.children.forEach((c, b) => {
      const q = lay.pos[c];
      const mid = (p.x + q.x) / 2;
      const cls = ["aog-edge", n.type === "or" ? "or-edge" : "and-edge"];
      if (!w.kept[c]) cls.push("pruned");
      if (n.type === "or" && w.chosenChild.get(n.index) === c) cls.push("chosen");
      if (n.index === w.next && opts.pending === b) cls.push("pending");
      edges.append(
        svg("path", {
          class: cls.join(" "),
          "data-or-node": n.type === "or" ? n.index : null,
          "data-branch": n.type === "or" ? b : null,
          d: `M${p.x + 7},${p.y} C${mid},${p.y} ${mid},${q.y} ${q.x - 7},${q.y}`,
        }),
      );
      if (n.type === "or") {
        const key = svg(
          "g",
          {
            class: `branch-key${w.kept[c] ? "" : " pruned"}${n.index === w.next ? " live" : ""}`,
            "data-or-node": n.index,
            "data-branch": b,
            transform: `translate(${q.x - 21},${q.y - 7})`,
          },
          svg("rect", { width: 14, height: 14, rx: 3 }),
          svg("text", { x: 7, y: 11, "text-anchor": "middle" }, String(b + 1)),
        );
        if (opts.onChoose && (n.index === w.next || orderOf.has(n.index))) {
          key.classList.add("clickable");
          key.addEventListener("click", () => opts.onChoose(n.index, b));
        }
        edges.append(key);
      }
    });
  }
  for (const n of nodes) {
    const p = lay.pos[n.index];
    const cls = ["aog-node", `aog-${n.type}`];
    if (isEpsilon(n)) cls.push("aog-eps");
    if (!w.kept[n.index]) cls.push("pruned");
    if (onPath.has(n.index)) cls.push("on-path");
    if (n.index === w.next) cls.push("current");
    const g = svg("g", {
      class: cls.join(" "),
      transform: `translate(${p.x},${p.y})`,
      "data-node": n.index,
    });
    if (n.type === "or") {
      g.append(svg("path", { d: "M0,-8 L8,0 L0,8 L-8,0 Z" }));
      g.append(svg("text", { class: "or-label", x: 10, y: -7 }, shortLabel(displayLabel(n.label))));
      if (orderOf.has(n.index) || n.index === w.next) {
        const num = orderOf.get(n.index) ?? w.orNodes.length + 1;
        g.append(
          svg("circle", { class: "or-order", cx: -12, cy: 9, r: 7 }),
          svg("text", { class: "or-order-text", x: -12, y: 12, "text-anchor": "middle" }, num),
        );
      }
      const sug = opts.suggestion?.get?.(n.index);
      if (sug && w.kept[n.index]) g.setAttribute("data-suggested", sug.branch);
      if (opts.onSelectOrNode) {
        g.classList.add("clickable");
        g.addEventListener("click", () => opts.onSelectOrNode(n.index));
      }
      g.append(svg("title", {}, `${n.label} (or-node ${n.index})`));
    } else if (n.type === "and" && !isEpsilon(n)) {
      g.append(svg("circle", { r: 5 }));
      if (n.label) g.append(svg("text", { class: "and-label", x: 8, y: -7 }, shortLabel(n.label)));
      g.append(svg("title", {}, `${n.label || "and-node"}: children in time order`));
    } else {
      const text = leafText(n);
      if (isEpsilon(n)) {
        g.append(svg("text", { class: "eps", x: 0, y: 4 }, "ε"));
        g.append(svg("title", {}, "ε: this branch does nothing"));
      } else {
        const width = 8 + text.length * 6.6;
        const fail = n.atomic?.action === "task_fail";
        g.append(
          svg("rect", {
            class: fail ? "leaf-box fail" : "leaf-box",
            x: -4,
            y: -9,
            width,
            height: 18,
            rx: 4,
          }),
        );
        g.append(svg("text", { class: "leaf-text", x: 0, y: 4 }, text));
        if (stepOf.has(n.index)) {
          // Right of the box: the left side holds the or-node's branch number.
          g.append(svg("text", { class: "step-num", x: width + 2, y: 4 }, `#${stepOf.get(n.index)}`));
        }
      }
    }
    nodeLayer.append(g);
  }
  svgEl.append(edges, nodeLayer);
  fitLabels(svgEl, lay);
  return { walk: w, layout: lay };
}

// Labels must end before the branch numbers of the next column: trim what the browser
// measures as too long (the full label stays in the node's tooltip and the or-node list).
function fitLabels(svgEl, lay) {
  const room = lay.colWidth - 34;
  for (const t of svgEl.querySelectorAll(".or-label, .and-label")) {
    let text = t.textContent;
    if (!t.getComputedTextLength) return;
    while (text.length > 4 && t.getComputedTextLength() > room) {
      text = text.slice(0, -1);
      t.textContent = `${text.replace(/\s+$/, "")}…`;
    }
  }
}

// Long or-node labels (O{open(tea_box) | ε}) would run into the next column.
function shortLabel(label) {
  const s = String(label || "");
  return s.length > 24 ? `${s.slice(0, 23)}…` : s;
}

/** The or-nodes of an AOG in depth-first order (all of them, not only one parse's). */
export function allOrNodes(aog) {
  const out = [];
  const visit = (i) => {
    const n = aog.nodes[i];
    if (n.type === "or") out.push(n);
    for (const c of n.children) visit(c);
  };
  if (aog.nodes.length) visit(0);
  return out;
}

/** A branch's short description: its leaf text or the or-node/and-node it leads to. */
export function branchText(aog, orNode, b) {
  const c = aog.nodes[aog.nodes[orNode].children[b]];
  if (!c) return "";
  if (c.type === "leaf") return leafText(c);
  if (isEpsilon(c)) return "ε (nothing)";
  if (c.type === "or") return c.label;
  // An and-node: show its first two leaves so the branch is recognisable.
  const leaves = [];
  const collect = (i) => {
    const n = aog.nodes[i];
    if (n.type === "leaf") leaves.push(leafText(n));
    else for (const ch of n.children) collect(ch);
  };
  collect(c.index);
  const head = leaves.slice(0, 3).join(", ") + (leaves.length > 3 ? ", …" : "");
  // A named piece (Plan, FromPotHot) reads best by its name, then how it starts.
  if (c.label && c.label !== "ε") return head ? `${c.label}: ${head}` : c.label;
  return head || title(c.id);
}
