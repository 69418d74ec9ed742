// The page of a running emulator: polls the JSON API (docs/live.md), plots with uPlot.
"use strict";

const WINDOW = 10;           // s of the plots
const SERIES_EVERY = 200;    // ms between /api/series polls
const STATE_EVERY = 500;     // ms between /api/state polls
const token = new URLSearchParams(location.search).get("token");
const $ = (id) => document.getElementById(id);

const STALE = 2000;          // ms without a new snapshot: the run has ended or stalled
let seq = 0, t0 = null, faults = [], lastNew = Date.now();
const data = {};             // column name -> array, over the plotted window

async function api(method, path, body) {
  const headers = {"Content-Type": "application/json"};
  if (token) headers["Authorization"] = "token " + token;
  const response = await fetch(path, method === "GET" ? {} : {method, headers, body: JSON.stringify(body || {})});
  const payload = await response.json();
  if (!response.ok) throw new Error(payload.error || response.statusText);
  return payload;
}

function say(text) { $("message").textContent = text || ""; }

// -- plots ---------------------------------------------------------------------------------

const COLOURS = ["#d62728", "#2ca02c", "#1f77b4", "#9467bd"];
const VALVES = ["sl", "bl", "se", "be"];
const PLOTS = [
  {id: "plot-pressure", title: "chamber pressure p_ch [bar]", lines: [["p_ch", "p_ch", 1e-5, "#1f77b4"]]},
  {id: "plot-position", title: "piston x_pst and set-point [mm]",
   lines: [["x_pst", "x_pst", 1e3, "#2ca02c"], ["x_set", "set-point", 1e3, "#000"]]},
  {id: "plot-duties", title: "duty cycles [%]", lines: VALVES.map((v, k) => ["md_" + v, "md_" + v, 100, COLOURS[k]])},
  {id: "plot-currents", title: "solenoid currents [A]", lines: VALVES.map((v, k) => ["i_" + v, "i_" + v, 1, COLOURS[k]])},
];

function plotWidth() {
  return Math.max(300, $("plots").clientWidth - 10);
}

function makePlot(spec) {
  const el = $(spec.id);
  const opts = {
    title: spec.title, width: plotWidth(), height: 170,
    scales: {x: {time: false}},
    axes: [{label: "s"}, {}],
    series: [{label: "t"}, ...spec.lines.map(([, label, , stroke]) => ({label, stroke, width: 1.5,
              dash: label === "set-point" ? [6, 4] : undefined}))],
  };
  spec.plot = new uPlot(opts, [[], ...spec.lines.map(() => [])], el);
}

function redraw() {
  const x = (data.timestamp || []).map((ts) => ts - t0);
  for (const spec of PLOTS) {
    const ys = spec.lines.map(([col, , scale]) => (data[col] || []).map((v) => v == null ? null : v * scale));
    spec.plot.setData([x, ...ys]);
  }
}

async function pollSeries() {
  try {
    const s = await api("GET", "/api/series?since=" + seq);
    seq = s.seq;
    const n = s.columns.timestamp.length;
    if (n) {
      lastNew = Date.now();
      if (t0 === null) t0 = s.columns.timestamp[0];
      for (const [name, values] of Object.entries(s.columns)) data[name] = (data[name] || []).concat(values);
      const ts = data.timestamp, cut = ts.findIndex((v) => v >= ts[ts.length - 1] - WINDOW);
      if (cut > 0) for (const name of Object.keys(data)) data[name] = data[name].slice(cut);
      redraw();
    }
  } catch (e) { say("lost the emulator: " + e.message); }
  setTimeout(pollSeries, SERIES_EVERY);
}

// -- figures, faults, scenario -------------------------------------------------------------

const us = (s) => (s * 1e6).toFixed(0) + " us";
const max = (values) => values && values.length ? Math.max(...values) : NaN;

function showSnapshot(s) {
  const names = ["Stopped", "Running", "Paused", "Fault"];
  const state = names[s.run_state];
  $("run-state").textContent = state;
  $("run-state").className = "badge " + state;
  $("sim-time").textContent = s.t.toFixed(3);
  $("rt-factor").textContent = s.loop.rt_factor.toFixed(3);
  $("cmd-timeout").hidden = !s.command_timed_out;
  $("bus-down").hidden = !!s.bus.up;
  $("cycles").textContent = s.loop.cycles;
  $("lateness").textContent = us(s.loop.lateness) + ", " + us(max(data.lateness));
  $("execution").textContent = us(s.loop.execution) + ", " + us(max(data.execution));
  $("overruns").textContent = s.loop.overruns;
  $("frames").textContent = s.bus.frames_in + " / " + s.bus.frames_out;
  $("protection-errors").textContent = s.bus.protection_errors;
  $("command-timeouts").textContent = s.bus.command_timeouts;
  const events = ["error_frames", "bus_off", "send_errors", "recv_errors", "dropped_while_down", "disconnects", "reconnects"]
    .filter((k) => s.bus[k]).map((k) => k + " " + s.bus[k]);
  $("bus-events").textContent = events.join(", ") || "none";
  $("p-ch").textContent = (s.signal.p_ch / 1e5).toFixed(3);
  $("x-pst").textContent = (s.signal.x_pst * 1e3).toFixed(2);
}

function showFaults(active) {
  const list = $("active-faults");
  list.replaceChildren(...active.map((f) => {
    const li = document.createElement("li");
    const params = Object.entries(f.params).map(([k, v]) => k + "=" + v).join(", ");
    li.textContent = `${f.id} (${params}) since ${f.t.toFixed(3)} s `;
    const clear = document.createElement("button");
    clear.textContent = "Clear";
    clear.className = "clear";
    clear.onclick = () => api("DELETE", "/api/faults/" + encodeURIComponent(f.id)).then(() => say(""), (e) => say(e.message));
    li.append(clear);
    return li;
  }));
}

function showScenario(sc) {
  $("scenario").hidden = !sc;
  if (!sc) return;
  $("scenario-name").textContent = sc.name;
  $("scenario-progress").value = sc.progress;
  $("verdicts").replaceChildren(...sc.verdicts.map((v) => {
    const li = document.createElement("li");
    li.className = v.passed === null ? "pending" : v.passed ? "pass" : "fail";
    li.textContent = `${v.passed === null ? "…" : v.passed ? "PASS" : "FAIL"} ${v.name}${v.detail ? ": " + v.detail : ""}`;
    return li;
  }));
}

async function pollState() {
  try {
    const st = await api("GET", "/api/state");
    if (st.snapshot) showSnapshot(st.snapshot);
    if (Date.now() - lastNew > STALE) {
      $("run-state").textContent = "no new data (run ended?)";
      $("run-state").className = "badge";
    }
    // Updates the loop's process could not hand to this page's server at once (it was behind).
    $("dropped").textContent = st.dropped;
    $("dropped").className = st.dropped ? "warn" : "";
    showFaults(st.active_faults);
    showScenario(st.scenario);
    $("events").replaceChildren(...st.events.map((r) => {
      const li = document.createElement("li");
      li.textContent = `${r.t.toFixed(3)} s ${r.action} ${r.id} ${r.cause}`;
      return li;
    }));
  } catch (e) { say("lost the emulator: " + e.message); }
  setTimeout(pollState, STATE_EVERY);
}

function buildFaultForm(chosen) {
  const kind = faults.find((f) => f.name === chosen);
  $("fault-doc").textContent = kind.doc;
  $("fault-params").replaceChildren(...kind.params.map((p) => {
    const label = document.createElement("label");
    label.textContent = p.name + (p.unit && p.unit !== "-" ? ` [${p.unit}]` : "") + " ";
    let input;
    if (p.choices.length) {
      input = document.createElement("select");
      input.append(...p.choices.map((c) => new Option(c, c)));
    } else {
      input = document.createElement("input");
      input.type = p.kind === "number" || p.kind === "integer" ? "number" : "text";
      input.step = "any";
      input.placeholder = p.required ? "required" : "default " + (p.default ?? "none");
    }
    if (p.default != null) input.value = p.default;
    input.name = p.name;
    input.dataset.kind = p.kind;
    input.title = p.doc;
    label.append(input);
    return label;
  }));
}

async function inject(event) {
  event.preventDefault();
  const params = {};
  for (const input of $("fault-params").querySelectorAll("input, select")) {
    if (input.value === "") continue;
    const numeric = input.dataset.kind === "number" || input.dataset.kind === "integer";
    params[input.name] = numeric ? Number(input.value) : input.value;
  }
  const body = {fault: $("fault-kind").value, params};
  if ($("fault-duration").value !== "") body.duration = Number($("fault-duration").value);
  try {
    const r = await api("POST", "/api/faults", body);
    say("");
    $("message").dataset.lastId = r.id;
  } catch (e) { say(e.message); }
}

async function start() {
  PLOTS.forEach(makePlot);
  window.addEventListener("resize", () => PLOTS.forEach((p) => p.plot.setSize({width: plotWidth(), height: 170})));
  for (const button of document.querySelectorAll("button[data-action]")) {
    button.onclick = () => api("POST", "/api/" + button.dataset.action).then(() => say(""), (e) => say(e.message));
  }
  faults = (await api("GET", "/api/faults")).faults;
  $("fault-kind").append(...faults.map((f) => new Option(`${f.name}: ${f.doc}`, f.name)));
  $("fault-kind").onchange = () => buildFaultForm($("fault-kind").value);
  buildFaultForm(faults[0].name);
  $("fault-form").onsubmit = inject;
  pollSeries();
  pollState();
}

start();
