// The teleop session's overlay on Meshcat's page (served by drake_suture.teleop.page): the
// status line, the legend, the gamepad's rumble, and no scrolling on the person's keys.
(function () {
  "use strict";
  const NO_SCROLL = ["Space", "ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight", "PageUp", "PageDown", "Home", "End"];
  // The keys are the person's: Space and the arrows never scroll the page (Meshcat's own
  // handler still sees them: the default action is what is prevented, not the event).
  window.addEventListener("keydown", (e) => { if (NO_SCROLL.includes(e.code)) e.preventDefault(); }, true);
  window.addEventListener("keyup", (e) => { if (e.code === "Space") e.preventDefault(); }, true);

  const el = (tag, id, parent) => { const e = document.createElement(tag); if (id) e.id = id; (parent || document.body).appendChild(e); return e; };
  const bar = el("div", "teleop-status");
  const line = el("div", "teleop-status-line", bar);
  const detail = el("div", "teleop-status-detail", bar);
  const legend = el("div", "teleop-legend");
  const LEGEND = [
    ["#1ad933", "green ghost: the grasp the guidance leads to (z*)"],
    ["#ffe01a", "ghost turns yellow: the jaws are within the grasp tolerances: close (Space)"],
    ["#3373ff", "blue ghost: the grasp the jaws would take now"],
    ["#e61a1a", "red arrow: the guidance force (at the jaws and at the MTM handle)"],
    ["#ff991a", "orange: your hand target"],
    ["#d9d9e6", "needle (red tip); instrument: black shaft, grey wrist, silver jaws"],
  ];
  legend.innerHTML = LEGEND.map(([c, t]) => `<div><span class="swatch" style="background:${c}"></span>${t}</div>`).join("");
  const rumbleRow = el("label", "teleop-rumble", legend);
  rumbleRow.innerHTML = '<input type="checkbox" id="teleop-rumble-on" checked> gamepad rumble: the guidance force';
  rumbleRow.style.display = "none";
  const rumbleOn = rumbleRow.querySelector("input");
  rumbleOn.addEventListener("keydown", (e) => e.preventDefault());  // (Space must not toggle it)

  const page = { state: { kind: "loading" }, ready: false };
  window.teleopPage = page;

  // Ready: Meshcat's websocket is open and the key map (its controls) has arrived, so that
  // the start key works when the page says to press it.
  function pageReady() {
    const v = window.viewer, s = page.state;
    return !!(v && v.connection && v.connection.readyState === 1 && v.gui_controllers
              && s.start_control && s.start_control in v.gui_controllers);
  }

  function render() {
    const s = page.state;
    let text = s.status || "", level = s.level || "info";
    if (s.kind === "loading" || (s.kind === "waiting" && !page.ready)) {
      text = "Loading the scene and the key map \u2026 (the simulation has not started)";
      level = "info";
    }
    line.textContent = text;
    detail.textContent = s.detail || "";
    bar.className = "level-" + level;
  }

  function pad() {
    const pads = navigator.getGamepads ? navigator.getGamepads() : [];
    for (const p of pads) if (p && p.connected) return p;
    return null;
  }

  // The rumble: every 100 ms while the session runs, the newest guidance force over its limit.
  let rumbling = false;
  setInterval(() => {
    const p = pad();
    rumbleRow.style.display = p && p.vibrationActuator ? "block" : "none";
    const s = page.state;
    if (!p || !p.vibrationActuator) return;
    if (s.kind === "running" && rumbleOn.checked && s.force_limit_n > 0) {
      const m = Math.min(1, Math.max(0, s.force_n / s.force_limit_n));
      p.vibrationActuator.playEffect("dual-rumble", { startDelay: 0, duration: 150, strongMagnitude: m, weakMagnitude: m });
      rumbling = true;
    } else if (rumbling) {
      if (p.vibrationActuator.reset) p.vibrationActuator.reset();
      rumbling = false;
    }
  }, 100);

  setInterval(() => {
    const r = pageReady();
    if (r !== page.ready) { page.ready = r; render(); }
  }, 200);

  const source = new EventSource("state");
  source.onmessage = (ev) => {
    page.state = JSON.parse(ev.data);
    page.ready = pageReady();
    render();
    if (page.state.kind === "ended") source.close();  // the verdict stays on the page
  };
  render();
})();
