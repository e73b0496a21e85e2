// Autosave with a visible state: "Saved", "Unsaved changes", "Saving…", "Conflict",
// "Not saved". One save in flight at a time; edits made meanwhile are sent right after it.
// A 409 stops autosaving for good (the page shows the conflict; nothing is overwritten);
// an unreachable or failing service (no answer, 5xx) is retried; other refusals wait for
// the next edit.

import { ApiError } from "./api.js";
import { debounce, toast } from "./ui.js";

const LABELS = {
  saved: "Saved",
  dirty: "Unsaved changes",
  saving: "Saving…",
  conflict: "Conflict",
  error: "Not saved",
};

export class Autosave {
  /**
   * send(): Promise, saves the current state (its own version bookkeeping);
   * snapshot(): a string that changes whenever the state does; statusEl shows the state;
   * onConflict(err) is called once on a 409.
   */
  constructor({ send, snapshot, statusEl, onConflict, delay = 600, retryMs = 3000 }) {
    Object.assign(this, { send, snapshot, statusEl, onConflict, retryMs });
    this.state = "saved";
    this.inFlight = null;
    this.again = false;
    this.retryTimer = null;
    this.scheduled = debounce(() => this.save(), delay);
    this.show("saved");
    window.addEventListener("beforeunload", (e) => {
      if (this.unsaved) {
        this.flush();
        e.preventDefault();
      }
    });
  }

  get unsaved() {
    return ["dirty", "saving", "error"].includes(this.state);
  }

  show(state, message) {
    this.state = state;
    this.statusEl.dataset.state = state;
    this.statusEl.textContent = LABELS[state];
    this.statusEl.title = message || LABELS[state];
  }

  /** The state changed: save soon. */
  changed() {
    if (this.state === "conflict") return;
    this.show("dirty");
    this.scheduled();
  }

  /** Save now what is unsaved (nothing to send when it is all saved). */
  flush() {
    if (this.state === "dirty" || this.state === "error") this.scheduled.flush();
  }

  async save() {
    if (this.state === "conflict") return;
    if (this.inFlight) {
      this.again = true;
      return;
    }
    clearTimeout(this.retryTimer);
    this.show("saving");
    const sent = this.snapshot();
    this.inFlight = this.send();
    try {
      await this.inFlight;
      if (this.snapshot() === sent && !this.again) this.show("saved");
      else this.again = true;
    } catch (err) {
      if (err instanceof ApiError && err.status === 409) {
        this.show("conflict", err.message);
        this.onConflict(err);
      } else {
        this.show("error", err.message);
        toast(`Not saved: ${err.message}`, "error", 8000);
        if (!(err instanceof ApiError) || err.status === 0 || err.status >= 500) {
          this.retryTimer = setTimeout(() => {
            if (this.state === "error") this.save();
          }, this.retryMs);
        }
      }
    } finally {
      this.inFlight = null;
    }
    if (this.again && this.state !== "conflict" && this.state !== "error") {
      this.again = false;
      this.save();
    }
  }
}
