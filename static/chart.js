// Small SVG line charts for training curves: several named series over a shared x axis.

import { svg } from "./ui.js";

const COLORS = ["#2f6fde", "#e8590c", "#2b9348", "#c2255c", "#7048e8", "#0c8599"];

function niceTicks(lo, hi, n = 4) {
  if (!(hi > lo)) return [lo];
  const step = 10 ** Math.floor(Math.log10((hi - lo) / n));
  const err = ((hi - lo) / n) / step;
  const mult = err >= 7.5 ? 10 : err >= 3.5 ? 5 : err >= 1.5 ? 2 : 1;
  const s = mult * step;
  const out = [];
  for (let v = Math.ceil(lo / s) * s; v <= hi + 1e-9; v += s) out.push(Number(v.toPrecision(6)));
  return out;
}

/**
 * series: [{name, points: [[x, y], ...]}]. opts: yMin, yMax (fixed range, e.g. 0..1 for
 * accuracies), format(y) for tick labels, empty (text when there is nothing yet).
 */
export function lineChart(svgEl, series, opts = {}) {
  const W = 420;
  const H = 180;
  const m = { l: 44, r: 10, t: 10, b: 24 };
  svgEl.replaceChildren();
  // The legend sits above the plot, wrapped into rows, so it never covers a line.
  const showLegend = series.length > 1 || opts.legend;
  const legendItems = [];
  if (showLegend) {
    let x = m.l;
    let row = 0;
    series.forEach((s, i) => {
      const w = 28 + s.name.length * 6.2;
      if (x + w > W - m.r && x > m.l) {
        x = m.l;
        row += 1;
      }
      legendItems.push({ x, y: 8 + row * 13, name: s.name, color: COLORS[i % COLORS.length] });
      x += w;
    });
    m.t = 18 + row * 13 + 6;
  }
  const all = series.flatMap((s) => s.points).filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
  if (!all.length) {
    svgEl.append(svg("text", { x: W / 2, y: H / 2, "text-anchor": "middle", class: "chart-empty" }, opts.empty || "No points yet"));
    return;
  }
  const xs = all.map((p) => p[0]);
  const ys = all.map((p) => p[1]);
  const x0 = Math.min(...xs);
  const x1 = Math.max(...xs, x0 + 1);
  let y0 = opts.yMin ?? Math.min(...ys);
  let y1 = opts.yMax ?? Math.max(...ys);
  if (y1 - y0 < 1e-9) {
    y0 -= 0.5;
    y1 += 0.5;
  }
  const sx = (x) => m.l + ((x - x0) / (x1 - x0)) * (W - m.l - m.r);
  const sy = (y) => H - m.b - ((y - y0) / (y1 - y0)) * (H - m.t - m.b);
  const fmt = opts.format || ((v) => String(Number(v.toPrecision(3))));
  const grid = svg("g", { class: "chart-grid" });
  for (const t of niceTicks(y0, y1)) {
    grid.append(
      svg("line", { x1: m.l, x2: W - m.r, y1: sy(t), y2: sy(t) }),
      svg("text", { x: m.l - 6, y: sy(t) + 4, "text-anchor": "end" }, fmt(t)),
    );
  }
  for (const t of niceTicks(x0, x1, 5)) {
    if (!Number.isInteger(t)) continue;
    grid.append(svg("text", { x: sx(t), y: H - 6, "text-anchor": "middle" }, String(t)));
  }
  svgEl.append(grid);
  series.forEach((s, i) => {
    const pts = s.points.filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
    if (!pts.length) return;
    const color = COLORS[i % COLORS.length];
    const d = pts.map(([x, y], j) => `${j ? "L" : "M"}${sx(x).toFixed(1)},${sy(y).toFixed(1)}`).join(" ");
    svgEl.append(svg("path", { class: "chart-line", d, stroke: color, "data-series": s.name }));
    const [lx, ly] = pts[pts.length - 1];
    svgEl.append(svg("circle", { cx: sx(lx), cy: sy(ly), r: 3, fill: color }));
  });
  if (showLegend) {
    const legend = svg("g", { class: "chart-legend" });
    for (const item of legendItems) {
      legend.append(
        svg("rect", { x: item.x, y: item.y, width: 10, height: 3, fill: item.color }),
        svg("text", { x: item.x + 14, y: item.y + 5 }, item.name),
      );
    }
    svgEl.append(legend);
  }
}
