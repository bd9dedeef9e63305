// The operator's dashboard: the daemon's status over the WebSocket (REST polling while it is down),
// commands over REST with the bearer token. No build step, no dependencies.
"use strict";

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = "shotcrete-token";

// ---------------------------------------------------------------- token
(function takeTokenFromUrl() {
  const m = location.hash.match(/token=([^&]+)/);
  if (m) {
    localStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + location.search); // keep it out of the address bar
  }
})();
const token = () => localStorage.getItem(TOKEN_KEY) || "";

function askToken() {
  const dlg = $("token-dialog");
  if (!dlg.open) dlg.showModal();
}
$("token-save").addEventListener("click", () => {
  localStorage.setItem(TOKEN_KEY, $("token-input").value.trim());
  connect();
});

// ---------------------------------------------------------------- REST
async function api(method, path, body) {
  const headers = { Authorization: `Bearer ${token()}` };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try { data = await res.json(); } catch (e) { data = null; }
  if (res.status === 401) askToken();
  if (!res.ok) throw new Error((data && data.detail) || `${res.status} ${res.statusText}`);
  return data;
}

function say(text, error = false) {
  const m = $("message");
  m.textContent = text;
  m.className = error ? "message error" : "message";
}

function planOptions() {
  const out = {};
  const pick = (id, key) => { const v = $(id).value; if (v !== "") out[key] = Number(v); };
  pick("opt-start", "start_ahead_m");
  pick("opt-length", "length_m");
  pick("opt-thickness", "thickness_mm");
  return out;
}

const COMMANDS = {
  scan: () => api("POST", "/api/jobs/scan"),
  plan: () => api("POST", "/api/jobs/plan", planOptions()),
  spray: () => api("POST", "/api/jobs/spray", status && status.plan ? { plan_id: status.plan.id } : {}),
  pause: () => api("POST", "/api/pause"),
  resume: () => api("POST", "/api/resume"),
  abort: () => api("POST", "/api/abort"),
  ack: () => api("POST", "/api/ack"),
};

document.querySelectorAll("button[data-cmd]").forEach((b) => {
  b.addEventListener("click", async () => {
    const cmd = b.dataset.cmd;
    try {
      const r = await COMMANDS[cmd]();
      say(r && r.message ? r.message : `${cmd}: accepted`);
    } catch (e) {
      say(`${cmd}: ${e.message}`, true);
    }
  });
});

// The E-stop needs no token and is never disabled; it retries until the daemon confirms.
$("estop").addEventListener("click", async () => {
  for (let i = 0; i < 5; i++) {
    try {
      const r = await api("POST", "/api/estop", { source: "dashboard" });
      say(r.message, true);
      return;
    } catch (e) {
      say(`E-stop not confirmed (${e.message}), retrying…`, true);
    }
  }
});

// ---------------------------------------------------------------- status
let status = null;
let lastEvent = 0;
let planId = null;
let reportsFor = null;

function merge(state, changes) {
  const out = Object.assign({}, state);
  for (const [k, v] of Object.entries(changes)) {
    out[k] = (v && typeof v === "object" && !Array.isArray(v) && out[k] && typeof out[k] === "object" && !Array.isArray(out[k]))
      ? merge(out[k], v) : v;
  }
  return out;
}

const ENABLED = {
  scan: (s) => ["idle", "ready"].includes(s.state),
  plan: (s) => ["idle", "ready"].includes(s.state) && !!s.scan,
  spray: (s) => s.state === "ready",
  pause: (s) => s.state === "spraying",
  resume: (s) => s.state === "paused",
  abort: (s) => ["scanning", "planning", "spraying", "paused"].includes(s.state),
  ack: (s) => ["fault", "estop"].includes(s.state),
};

const fmt = (v, unit) => (v === null || v === undefined) ? "–" : (unit === "m" ? v.toFixed(3) : v.toFixed(2));

function render(s) {
  status = s;
  const st = $("state");
  st.textContent = s.state;
  st.className = `state state-${s.state}`;
  document.querySelectorAll("button[data-cmd]").forEach((b) => { b.disabled = !ENABLED[b.dataset.cmd](s); });

  const job = s.job;
  if (job) {
    const pct = Math.round(100 * (job.fraction || 0));
    $("job-title").textContent = `${job.kind} ${job.id}: ${job.phase}`;
    $("job-bar").style.width = `${pct}%`;
    $("job-detail").textContent = job.kind === "spray"
      ? `${pct} % · segment ${job.segment}/${job.segments} (${job.executor}) · spray ${job.spraying ? "on" : "off"} · ${job.remaining_s} s left`
      : `${pct} %`;
    $("jobline").textContent = `${job.kind}: ${job.phase} · ${pct} %`;
  } else {
    $("job-title").textContent = "none";
    $("job-bar").style.width = "0";
    $("job-detail").textContent = "";
    $("jobline").textContent = s.plan && s.plan.loaded ? `plan ${s.plan.id} loaded` : "no job";
  }

  const fl = $("fault-list");
  fl.replaceChildren(...(s.faults.length ? s.faults.map((f) => li(`${f.code}: ${f.message}`))
                                          : [li("none", "muted")]));
  const cond = Object.values(s.conditions);
  $("conditions").textContent = cond.length ? `present now: ${cond.join("; ")}` : "";

  $("pos-err").textContent = s.nozzle.position_error_mm === null ? "–" : s.nozzle.position_error_mm.toFixed(1);
  $("ang-err").textContent = s.nozzle.angle_error_deg === null ? "–" : s.nozzle.angle_error_deg.toFixed(2);

  $("joint-rows").replaceChildren(...s.joints.map((j) => {
    const tr = document.createElement("tr");
    const big = j.error !== null && Math.abs(j.error) > (j.unit === "m" ? 0.02 : 1.0);
    const cells = [[j.name, ""], [fmt(j.measured, j.unit), ""], [fmt(j.planned, j.unit), ""],
                   [fmt(j.error, j.unit), big ? "big" : ""], [j.unit === "m" ? "m" : "°", "muted"]];
    for (const [text, cls] of cells) {
      const td = document.createElement("td");
      td.textContent = text;
      if (cls) td.className = cls;
      tr.append(td);
    }
    return tr;
  }));

  const l = s.loop;
  $("loop-stats").textContent = `${l.healthy ? "healthy" : "NOT HEALTHY"} · period ${l.period_ms} ms · late p50 ${l.late_p50_ms} ms, `
    + `p99 ${l.late_p99_ms} ms, max ${l.late_max_ms} ms · ${l.missed} cycles skipped of ${l.ticks} · valves ${s.valves}`;

  if (s.view_url && !$("view3d").dataset.set) {
    $("view3d").src = s.view_url;
    $("view3d").dataset.set = "1";
    $("view3d").hidden = false;
    $("view-missing").hidden = true;
  }
  if (s.events.last > lastEvent) loadEvents();
  const pid = s.plan ? s.plan.id : null;
  if (pid !== planId) { planId = pid; loadPlan(); }
  const rkey = `${s.state}:${job ? job.id : ""}`;
  if (rkey !== reportsFor && !job) { reportsFor = rkey; loadReports(); }
}

function li(text, cls) {
  const e = document.createElement("li");
  e.textContent = text;
  if (cls) e.className = cls;
  return e;
}

let loadingEvents = false;
async function loadEvents() {
  if (loadingEvents) return;
  loadingEvents = true;
  try {
    const evs = await api("GET", `/api/events?after=${lastEvent}&limit=200`);
    const list = $("event-list");
    for (const ev of evs) {
      const e = li("", ev.level);
      const t = document.createElement("time");
      t.textContent = new Date(ev.time * 1000).toLocaleTimeString();
      e.append(t, `${ev.kind}: ${ev.message}`);
      list.prepend(e);
      lastEvent = Math.max(lastEvent, ev.seq);
    }
    while (list.children.length > 200) list.lastChild.remove();
  } catch (e) { /* the next status retries */ }
  loadingEvents = false;
}

async function loadPlan() {
  if (!planId) { $("plan-summary").textContent = "no plan"; return; }
  try {
    const p = await api("GET", "/api/plan");
    const s = p.summary;
    $("plan-summary").textContent = `${p.id}${p.loaded ? " (loaded)" : " (sprayed)"}: section `
      + `${s.section_m[0]}–${s.section_m[1]} m, ${s.arcs} arcs × ${s.passes} passes, `
      + `${p.execution.duration_s} s, ${(100 * s.reachable).toFixed(1)} % reachable, predicted `
      + `${s.predicted_mean_mm} mm (CV ${(100 * s.predicted_cv).toFixed(1)} %)`
      + `; ${s.long_moves} transits (spray off), ${s.detours} round an obstacle`
      + (s.sweeping_moves ? `; ${s.sweeping_moves} would sweep the boom within the link clearance `
        + `of the cloud, no clear way round found (watch the boom there)` : "");
    $("plan-summary").classList.toggle("warn", Boolean(s.sweeping_moves));
  } catch (e) { $("plan-summary").textContent = e.message; }
}

async function loadReports() {
  try {
    const rs = await api("GET", "/api/reports?limit=10");
    $("report-list").replaceChildren(...(rs.length ? rs.map((r) => {
      const t = r.tracking.overall;
      return li(`${r.id}: ${r.outcome}, nozzle error mean ${t.position_error_mm.mean} mm / max `
        + `${t.position_error_mm.max} mm, ${t.angle_error_deg.mean}° / ${t.angle_error_deg.max}°`);
    }) : [li("none yet", "muted")]));
  } catch (e) { /* shown on the next try */ }
}

// ---------------------------------------------------------------- WebSocket, REST polling as fallback
let ws = null;
let backoff = 500;
let poller = null;

function setConn(text, down) {
  const c = $("conn");
  c.textContent = text;
  c.className = down ? "conn down" : "conn";
}

function poll(on) {
  if (on && !poller) {
    poller = setInterval(async () => {
      try { render(await (await fetch("/api/status")).json()); } catch (e) { setConn("daemon unreachable", true); }
    }, 1000);
  } else if (!on && poller) { clearInterval(poller); poller = null; }
}

async function connect() {
  if (ws) { ws.onclose = null; ws.close(); ws = null; }
  poll(true);
  let ticket;
  try {
    ticket = (await api("POST", "/api/ws-ticket")).ticket;
  } catch (e) {
    setConn(`live updates off (${e.message}); polling`, true);
    setTimeout(connect, Math.min(backoff *= 2, 10000));
    return;
  }
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}/ws/status?token=${encodeURIComponent(ticket)}`);
  ws.onopen = () => { backoff = 500; setConn("live", false); poll(false); };
  ws.onmessage = (m) => {
    const msg = JSON.parse(m.data);
    if (msg.type === "status") render(msg.status);
    else if (msg.type === "delta" && status) render(merge(status, msg.changes));
  };
  ws.onclose = (e) => {
    setConn(`live updates lost (${e.code}); reconnecting`, true);
    poll(true);
    setTimeout(connect, Math.min(backoff *= 2, 10000));
  };
}

connect();
