"""The browser's parse walk (static/aog.js) against the domain's own (ml.domain.aog): for
every parse of every task, the same or-nodes in the same order, the same plan, the same kept
nodes, and the same refusal of a branch out of range. The pages update plans from the JS walk
as people click, so the two must never disagree."""

from __future__ import annotations

import pytest

from ml.household import load_household

pytestmark = pytest.mark.browser


def test_js_walk_matches_the_domain_for_every_parse(new_context, server) -> None:  # type: ignore[no-untyped-def]
    domain = load_household()
    cases = []
    for name in domain.task_names:
        aog = domain.task(name).aog
        for choices in aog.parses():
            for k in range(len(choices) + 1):  # every prefix, the empty one included
                walk = aog.walk(choices[:k])
                cases.append(
                    {
                        "task": name,
                        "choices": choices[:k],
                        "or_nodes": list(walk.or_nodes),
                        "next": walk.next_or_node,
                        "plan": [str(a) for a in walk.plan],
                        "kept": [bool(x) for x in aog.kept_mask(choices[:k])],
                    }
                )
    aogs = {name: domain.task(name).aog.to_dict() for name in domain.task_names}
    # The page's CSP forbids eval; this test context alone may run its checking script.
    context = new_context()
    page = context.browser.new_context(bypass_csp=True, base_url=server.url).new_page()
    page.context.add_cookies(context.cookies())
    page.goto("/tasks")
    mismatches = page.evaluate(
        """async ([cases, aogs]) => {
          const m = await import("/static/aog.js");
          const norm = {};
          for (const [k, v] of Object.entries(aogs)) norm[k] = m.normalizeAog(v);
          const bad = [];
          for (const c of cases) {
            const aog = norm[c.task];
            const w = m.walk(aog, c.choices);
            const got = {
              or_nodes: w.orNodes, next: w.next,
              plan: m.planOf(aog, w).map((a) => `${a.action}(${a.object})`),
              kept: w.kept,
            };
            for (const key of ["or_nodes", "next", "plan", "kept"]) {
              if (JSON.stringify(got[key]) !== JSON.stringify(c[key])) {
                bad.push({task: c.task, choices: c.choices, key, want: c[key], got: got[key]});
              }
            }
          }
          const first = norm["make_tea"];
          const outOfRange = m.walk(first, [2]).error;
          const tooMany = m.walk(first, [1, 0]).error;
          return {bad: bad.slice(0, 5), n: cases.length, outOfRange, tooMany};
        }""",
        [cases, aogs],
    )
    page.context.close()
    assert mismatches["n"] == len(cases) > 100
    assert mismatches["bad"] == []
    assert "out of range 0..1" in mismatches["outOfRange"]
    assert "more than the parse has or-nodes" in mismatches["tooMany"]
