// Models (/models): activate a version (or roll back to an older one), then show the result.

import { models } from "./endpoints.js";
import { $$, toast } from "./ui.js";

for (const button of $$("[data-activate]")) {
  button.addEventListener("click", async () => {
    const label = button.dataset.label;
    button.disabled = true;
    try {
      await models.activate(button.dataset.kind, Number(button.dataset.version));
      toast(`${label} is now active.`, "ok");
      location.reload();
    } catch (err) {
      toast(`${label} not activated: ${err.message}`, "error", 8000);
      button.disabled = false;
    }
  });
}
