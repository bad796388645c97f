// The live-guidance page: draws the map and the robot, sends the person's commands.
// Plain script, no build step. Protocol: see ugrl/live/server.py.
"use strict";

(function () {
  const mapCanvas = document.getElementById("map");
  const ctx = mapCanvas.getContext("2d");
  const pad = document.getElementById("pad");
  const padCtx = pad.getContext("2d");
  const $ = (id) => document.getElementById(id);

  const view = {
    map: null, // {walls, via_points, start, goal}
    cell: 12, // pixels per cell
    decision: null, // the decision event the robot waits on (or last made)
    step: null, // the option being shown: {path, option, started, pace}
    trail: [], // executed paths of this episode
    robot: null, // [row, col]
    paused: false,
    frame: null, // the latest camera frame event (retrieval task)
    phase: null, // seek / found / carry (retrieval task)
    events: [], // every event received (for tests and debugging)
  };

  // -- connection --------------------------------------------------------------------
  const token = new URLSearchParams(location.search).get("token");
  let socket = null;

  function connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const query = token ? "?token=" + encodeURIComponent(token) : "";
    socket = new WebSocket(scheme + "://" + location.host + "/ws" + query);
    socket.onopen = () => setConnection(true);
    socket.onclose = () => {
      setConnection(false);
      setTimeout(connect, 1500);
    };
    socket.onmessage = (message) => {
      let event;
      try {
        event = JSON.parse(message.data);
      } catch (err) {
        return;
      }
      view.events.push(event);
      handle(event);
    };
  }

  function setConnection(on) {
    const badge = $("connection");
    badge.textContent = on ? "connected" : "disconnected";
    badge.classList.toggle("off", !on);
  }

  function send(message) {
    if (socket && socket.readyState === WebSocket.OPEN) {
      socket.send(JSON.stringify(message));
      return true;
    }
    notice("not connected: the command was not sent");
    return false;
  }

  function sendCommand(command) {
    const message = { type: "command", command: command };
    if (view.decision) message.decision = [view.decision.episode, view.decision.step];
    if (send(message)) addLog("sent " + describe(command), "");
  }

  // -- events from the server ----------------------------------------------------------
  function handle(event) {
    switch (event.type) {
      case "map":
        view.map = event;
        view.robot = event.via_points[event.start];
        $("camera-panel").hidden = event.task !== "retrieval";
        $("learner").textContent = event.learner || "tabular";
        resize();
        break;
      case "frame":
        showFrame(event);
        break;
      case "status":
        view.paused = event.paused;
        $("pause").textContent = event.paused ? "Resume" : "Pause";
        $("pause").classList.toggle("paused", event.paused);
        $("status").textContent =
          (event.running ? "running" : "idle") +
          (event.paused ? " (paused)" : "") +
          " · episodes " + event.episodes +
          (event.tasks ? " · " + event.tasks + " task(s) waiting" : "") +
          (event.maps && event.maps.length > 1
            ? " · map " + (event.map + 1) + "/" + event.maps.length + " · commands per map: " +
              event.maps.map((m) => m.name + " " + m.commands).join(", ")
            : "");
        $("next-map").hidden = !(event.maps && event.map + 1 < event.maps.length);
        $("next-map").disabled = event.running;
        if (!event.running && view.map) {
          view.robot = view.map.via_points[event.robot];
          $("robot").textContent = event.robot + (event.phase ? " (" + event.phase + ")" : "");
          if (event.options) {  // at rest: the start's options, as at a decision there
            $("here").textContent = "at " + event.robot;
            $("proposed").textContent = event.proposed || "";
            showValues(event);
          }
        }
        if (event.phase) showPhase(event.phase);
        break;
      case "episode":
        view.trail = [];
        view.step = null;
        view.robot = view.map.via_points[event.start];
        notice("episode " + event.episode + ": fetching the medicine from " + event.start, true);
        break;
      case "decision":
        view.decision = event;
        view.robot = view.map ? view.map.via_points[event.state] : view.robot;
        $("robot").textContent = event.state + (event.phase ? " (" + event.phase + ")" : "");
        $("proposed").textContent = event.proposed;
        if (event.phase) showPhase(event.phase);
        $("here").textContent = "at " + event.state;
        showValues(event);
        break;
      case "step":
        view.step = { path: event.path, option: event.option, started: performance.now(),
                      pace: Math.max(event.pace, 0.05) * 1000 };
        view.trail.push(event.path);
        view.robot = event.path[event.path.length - 1];
        $("executing").textContent = event.option + (event.refused ? " (refused)" : "") +
          (event.success === false ? " (failed: " + event.reason + ")" : "");
        if (event.refused) notice("refused: " + event.reason);
        if (event.phase) showPhase(event.phase);
        break;
      case "command":
        addLog(
          (event.accepted ? "✓ " : "✗ ") + describe(event.command) + " at " + event.state +
            (event.accepted ? "" : ": " + event.reason),
          event.accepted ? "accepted" : "refused"
        );
        if (!event.accepted) notice("refused " + describe(event.command) + ": " + event.reason);
        break;
      case "dropped":
        notice("not used " + describe(event.command) + ": " + event.reason);
        break;
      case "queue":
        $("queued").textContent = event.queued;
        break;
      case "episode_end":
        view.decision = null;
        $("proposed").textContent = "–";
        $("values").querySelector("tbody").replaceChildren();
        $("here").textContent = "";
        notice("episode " + event.episode + (event.reached_goal ? ": reached the goal" : ": stopped") +
               " after " + event.options + " options, " + event.commands + " command(s)", true);
        break;
      case "error":
        notice(event.message);
        break;
    }
  }

  function showPhase(phase) {
    view.phase = phase;
    const badge = $("phase");
    badge.textContent = phase;
    badge.className = "phase " + phase;
  }

  function showFrame(event) {
    // The latest head-camera frame (JPEG data URL, the detector's box drawn) and its numbers.
    view.frame = event;
    $("camera-panel").hidden = false;
    $("camera").src = event.image;
    const d = event.detection;
    $("det-found").textContent = d.found ? "found" : "not seen";
    $("det-bearing").textContent = d.bearing_deg === null ? "–" : d.bearing_deg.toFixed(1) + "°";
    $("det-distance").textContent = d.distance_m === null ? "–" : d.distance_m.toFixed(2) + " m";
    $("det-confidence").textContent = d.confidence.toFixed(2);
    $("det-option").textContent = event.option + " · " + event.phase;
  }

  function describe(command) {
    switch (command.kind) {
      case "subgoal": return "subgoal " + command.target;
      case "action": return "option " + command.option;
      case "discourage": return "discourage " + command.option;
      case "joystick": return "joystick (" + command.d_row.toFixed(2) + ", " + command.d_col.toFixed(2) + ")";
      default: return command.kind;
    }
  }

  function notice(text, info) {
    const box = $("notice");
    box.textContent = text;
    box.classList.toggle("info", !!info);
    box.hidden = false;
  }

  function addLog(text, cls) {
    const item = document.createElement("li");
    item.textContent = text;
    if (cls) item.className = cls;
    $("log").prepend(item);
  }

  function showValues(event) {
    const body = $("values").querySelector("tbody");
    body.replaceChildren();
    const rows = event.options.slice().sort((a, b) => b.q_comp - a.q_comp);
    for (const row of rows) {
      const tr = document.createElement("tr");
      if (row.option === event.proposed) tr.className = "proposed";
      for (const value of [row.option, row.q_task.toFixed(4), row.r_user.toFixed(4), row.q_comp.toFixed(4)]) {
        const td = document.createElement("td");
        td.textContent = value;
        tr.appendChild(td);
      }
      body.appendChild(tr);
    }
  }

  // -- drawing -------------------------------------------------------------------------
  function resize() {
    if (!view.map) return;
    const rows = view.map.walls.length, cols = view.map.walls[0].length;
    view.cell = Math.max(4, Math.floor(600 / Math.max(rows, cols)));
    mapCanvas.width = cols * view.cell;
    mapCanvas.height = rows * view.cell;
  }

  function px(point) {
    return [(point[1] + 0.5) * view.cell, (point[0] + 0.5) * view.cell];
  }

  function polyline(path, colour, width, dash) {
    if (!path || path.length < 2) return;
    ctx.save();
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.setLineDash(dash || []);
    ctx.beginPath();
    path.forEach((p, i) => (i ? ctx.lineTo(...px(p)) : ctx.moveTo(...px(p))));
    ctx.stroke();
    ctx.restore();
  }

  function along(path, fraction) {
    // The point a fraction of the way along a polyline (by length).
    const lengths = [0];
    for (let i = 1; i < path.length; i++) {
      lengths.push(lengths[i - 1] + Math.hypot(path[i][0] - path[i - 1][0], path[i][1] - path[i - 1][1]));
    }
    const goal = fraction * lengths[lengths.length - 1];
    for (let i = 1; i < path.length; i++) {
      if (lengths[i] >= goal) {
        const t = (goal - lengths[i - 1]) / Math.max(lengths[i] - lengths[i - 1], 1e-9);
        return [path[i - 1][0] + t * (path[i][0] - path[i - 1][0]), path[i - 1][1] + t * (path[i][1] - path[i - 1][1])];
      }
    }
    return path[path.length - 1];
  }

  // the map file's cells, coloured as envs/rendering.py draws them: wall, zone, slow floor, door
  const CELL_COLOURS = { "#": "#282828", ":": "#fad78c", "~": "#c8e1be", "+": "#965f2d" };

  function draw(now) {
    requestAnimationFrame(draw);
    pollGamepad();
    if (!view.map) return;
    const c = view.cell, walls = view.map.walls;
    ctx.fillStyle = "#f5f5f0";
    ctx.fillRect(0, 0, mapCanvas.width, mapCanvas.height);
    for (let r = 0; r < walls.length; r++) {
      for (let k = 0; k < walls[r].length; k++) {
        const colour = CELL_COLOURS[walls[r][k]];
        if (colour) {
          ctx.fillStyle = colour;
          ctx.fillRect(k * c, r * c, c, c);
        }
      }
    }
    view.trail.forEach((path, i) =>
      polyline(path, i === view.trail.length - 1 ? "#ff8c00" : "#e0b070", Math.max(2, c / 4)));
    if (view.decision) polyline(view.decision.plan, "#7b1fa2", Math.max(2, c / 5), [c / 2, c / 3]);
    ctx.font = Math.max(9, c * 0.8) + "px system-ui, sans-serif";
    for (const [name, cell] of Object.entries(view.map.via_points)) {
      const [x, y] = px(cell);
      const isObject = name === view.map.object;
      ctx.fillStyle = isObject ? "#e91e8c" : name === view.map.goal ? "#dc2828" : "#1e6edc";
      ctx.beginPath();
      ctx.arc(x, y, Math.max(4, c * 0.6), 0, 2 * Math.PI);
      ctx.fill();
      ctx.fillStyle = "#123";
      const label = isObject ? " medicine" : name === view.map.goal ? " goal" : "";
      ctx.fillText(name.replace("via-", "") + label, x + c * 0.7, y - c * 0.5);
    }
    let robot = view.robot;
    if (view.step) {
      const fraction = Math.min(1, (now - view.step.started) / view.step.pace);
      robot = along(view.step.path, fraction);
    }
    if (robot) {
      const [x, y] = px(robot);
      ctx.fillStyle = "#14a03c";
      ctx.strokeStyle = "#fff";
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.arc(x, y, Math.max(5, c * 0.8), 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
    }
    drawPad();
  }

  // -- the person's inputs -------------------------------------------------------------
  function viaPointAt(clientX, clientY) {
    const rect = mapCanvas.getBoundingClientRect();
    const x = ((clientX - rect.left) * mapCanvas.width) / rect.width;
    const y = ((clientY - rect.top) * mapCanvas.height) / rect.height;
    let best = null, bestDistance = Infinity;
    for (const [name, cell] of Object.entries(view.map.via_points)) {
      const [vx, vy] = px(cell);
      const d = Math.hypot(vx - x, vy - y);
      if (d < bestDistance) { best = name; bestDistance = d; }
    }
    return bestDistance <= Math.max(18, view.cell * 1.5) ? best : null;
  }

  mapCanvas.addEventListener("pointerdown", (e) => {
    if (!view.map) return;
    const name = viaPointAt(e.clientX, e.clientY);
    if (name) sendCommand({ kind: "subgoal", target: name });
  });

  function joystick(dRow, dCol, strength) {
    if (Math.hypot(dRow, dCol) < 1e-6) return;
    sendCommand({ kind: "joystick", d_row: dRow, d_col: dCol, strength: Math.min(1, Math.max(0.05, strength)) });
  }

  function discourage() {
    if (!view.decision) { notice("no choice to discourage yet"); return; }
    sendCommand({ kind: "discourage", option: view.decision.proposed });
  }

  function togglePause() { send({ type: view.paused ? "resume" : "pause" }); }

  const ARROWS = { ArrowUp: [-1, 0], ArrowDown: [1, 0], ArrowLeft: [0, -1], ArrowRight: [0, 1] };
  document.addEventListener("keydown", (e) => {
    if (e.target instanceof HTMLInputElement) return;
    if (ARROWS[e.key]) {
      e.preventDefault();
      if (!e.repeat) joystick(ARROWS[e.key][0], ARROWS[e.key][1], 1);
    } else if (e.key === "d" || e.key === "D") {
      discourage();
    } else if (e.key === " ") {
      e.preventDefault();
      togglePause();
    } else if (e.key === "f" || e.key === "F") {
      send({ type: "task" });
    }
  });

  $("task").addEventListener("click", () => send({ type: "task" }));
  $("next-map").addEventListener("click", () => send({ type: "next_map" }));
  $("pause").addEventListener("click", togglePause);
  $("discourage").addEventListener("click", discourage);

  // On-screen joystick: drag from the centre, release to send.
  let knob = null;
  function padVector(e) {
    const rect = pad.getBoundingClientRect();
    const x = (e.clientX - rect.left) / rect.width - 0.5, y = (e.clientY - rect.top) / rect.height - 0.5;
    return [y / 0.5, x / 0.5]; // (d_row, d_col), each in [-1, 1]
  }
  pad.addEventListener("pointerdown", (e) => { pad.setPointerCapture(e.pointerId); knob = padVector(e); });
  pad.addEventListener("pointermove", (e) => { if (knob) knob = padVector(e); });
  pad.addEventListener("pointerup", () => {
    if (knob) {
      const strength = Math.hypot(knob[0], knob[1]);
      if (strength > 0.15) joystick(knob[0], knob[1], strength);
    }
    knob = null;
  });
  function drawPad() {
    const w = pad.width, r = w / 2;
    padCtx.clearRect(0, 0, w, w);
    padCtx.strokeStyle = "#89a";
    padCtx.beginPath();
    padCtx.arc(r, r, r * 0.95, 0, 2 * Math.PI);
    padCtx.stroke();
    const k = knob || [0, 0];
    const scale = Math.min(1, 1 / Math.max(Math.hypot(k[0], k[1]), 1e-9));
    padCtx.fillStyle = knob ? "#1976d2" : "#567";
    padCtx.beginPath();
    padCtx.arc(r + k[1] * scale * r * 0.7, r + k[0] * scale * r * 0.7, r * 0.25, 0, 2 * Math.PI);
    padCtx.fill();
  }

  // Gamepad (the browser Gamepad API): left stick pushes once per decision; A discourages,
  // B pauses or resumes, Start fetches.
  const pressed = {};
  let stickDecision = null;
  function pollGamepad() {
    if (!navigator.getGamepads) return;
    for (const gp of navigator.getGamepads()) {
      if (!gp) continue;
      const [x, y] = [gp.axes[0] || 0, gp.axes[1] || 0];
      const strength = Math.hypot(x, y);
      const key = view.decision ? view.decision.episode + ":" + view.decision.step : "none";
      if (strength > 0.5 && stickDecision !== key) {
        stickDecision = key;
        joystick(y, x, Math.min(1, strength));
      }
      const edges = { 0: discourage, 1: togglePause, 9: () => send({ type: "task" }) };
      for (const [index, action] of Object.entries(edges)) {
        const down = !!(gp.buttons[index] && gp.buttons[index].pressed);
        const id = gp.index + ":" + index;
        if (down && !pressed[id]) action();
        pressed[id] = down;
      }
    }
  }

  // For tests and scripting: where a via point is on screen, and what arrived.
  window.ugrl = {
    view: view,
    viaPointClient(name) {
      const rect = mapCanvas.getBoundingClientRect();
      const [x, y] = px(view.map.via_points[name]);
      return [rect.left + (x * rect.width) / mapCanvas.width, rect.top + (y * rect.height) / mapCanvas.height];
    },
  };

  connect();
  requestAnimationFrame(draw);
})();
