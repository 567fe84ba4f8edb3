//! The researcher's page, behind its token: who is taking part (with their
//! links), how far they are, their condition by name, signals per minute,
//! last activity, what went wrong, their answers; the same as CSV; and
//! every participant's folder (log, robot, answers, delays) with the study
//! file as one archive. The page says when it loses the server.

use std::sync::Arc;

use axum::extract::{Path as UrlPath, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use super::Server;
use super::participant::Status;
use mirl::study::design::StatedRecord;
use mirl::study::folder::csv_field;

/// Compares without stopping at the first difference.
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn allowed(server: &Server, token: &str) -> bool {
    same(token, &server.researcher)
}

fn refused() -> Response {
    (StatusCode::NOT_FOUND, "No such page.").into_response()
}

#[derive(Serialize)]
struct Row {
    id: String,
    /// The participant's link, from the server's root (`/p/<token>`).
    link: String,
    #[serde(flatten)]
    status: Status,
    signals_per_minute: Option<f64>,
}

#[derive(Serialize)]
struct Overview {
    participants: Vec<Row>,
    conditions: Vec<String>,
    /// Participants per condition so far.
    assigned: Vec<usize>,
    /// Those who hold a place in the balance: finished, or still in the
    /// study and not away longer than the study's `drop_after_minutes`.
    holding: Vec<usize>,
    /// The questionnaire's question ids.
    questions: Vec<String>,
}

fn overview(server: &Server) -> Overview {
    let participants = server
        .participants
        .iter()
        .map(|p| {
            let status = p.status.lock().map(|s| s.clone()).unwrap_or_default();
            let signals_per_minute =
                (status.minutes > 0.0).then(|| status.signals as f64 / status.minutes);
            let link = format!("/p/{}", p.entry.token);
            Row { id: p.entry.id.clone(), link, status, signals_per_minute }
        })
        .collect();
    let conditions: Vec<String> = server
        .study
        .as_ref()
        .map(|s| s.conditions.iter().map(|c| c.name.clone()).collect())
        .unwrap_or_default();
    let assigned = server.roster.assigned(conditions.len());
    let holding = server.study.as_ref().map(|s| server.roster.holding(s)).unwrap_or_default();
    let questions =
        server.study.as_ref().map(|s| s.questions.iter().map(|q| q.id.clone()).collect());
    Overview {
        participants,
        conditions,
        assigned,
        holding,
        questions: questions.unwrap_or_default(),
    }
}

/// A participant's stated preferences before teaching (or `after`), as
/// `type: label (weight)` joined by `; `; empty before they gave them.
fn stated_words(record: Option<&StatedRecord>, after: bool) -> String {
    let Some(record) = record else { return String::new() };
    let Some(given) = (if after { &record.after } else { &record.before }) else {
        return String::new();
    };
    record
        .fruit_types
        .iter()
        .zip(given.labels.iter().zip(&given.weights))
        .map(|(kind, (label, weight))| format!("{kind}: {label} ({weight})"))
        .collect::<Vec<_>>()
        .join("; ")
}

/// The overview as CSV: one row per participant, one column per answer.
fn csv(overview: &Overview) -> String {
    let mut header: Vec<String> = [
        "participant",
        "link",
        "stage",
        "condition",
        "connected",
        "signals",
        "steps",
        "minutes",
        "signals_per_minute",
        "stop_estimate",
        "stop_estimate_at_least",
        "last_active_unix",
        "error",
        "stated_before",
        "stated_after",
    ]
    .iter()
    .map(|h| (*h).to_string())
    .collect();
    header.extend(overview.questions.iter().map(|q| format!("answer_{q}")));
    let mut out = header.join(",") + "\n";
    for row in &overview.participants {
        let s = &row.status;
        let stage = s.stage.map(|st| format!("{st:?}").to_lowercase()).unwrap_or_default();
        let mut fields = vec![
            row.id.clone(),
            row.link.clone(),
            stage,
            s.condition.clone().unwrap_or_default(),
            s.connected.to_string(),
            s.signals.to_string(),
            s.steps.to_string(),
            format!("{:.3}", s.minutes),
            row.signals_per_minute.map(|r| format!("{r:.3}")).unwrap_or_default(),
            s.stop_estimate.map(|e| format!("{:.4}", e.median)).unwrap_or_default(),
            s.stop_estimate.map(|e| format!("{:.4}", e.at_least)).unwrap_or_default(),
            s.last_active.map(|t| t.to_string()).unwrap_or_default(),
            s.error.clone().unwrap_or_default(),
            stated_words(s.stated.as_ref(), false),
            stated_words(s.stated.as_ref(), true),
        ];
        for q in &overview.questions {
            fields.push(s.answers.as_ref().and_then(|a| a.get(q)).cloned().unwrap_or_default());
        }
        out += &fields.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(",");
        out.push('\n');
    }
    out
}

pub(super) async fn table(
    State(server): State<Arc<Server>>,
    UrlPath(token): UrlPath<String>,
) -> Response {
    if !allowed(&server, &token) {
        return refused();
    }
    (
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
            (header::CONTENT_DISPOSITION, "attachment; filename=\"participants.csv\""),
        ],
        csv(&overview(&server)),
    )
        .into_response()
}

pub(super) async fn status(
    State(server): State<Arc<Server>>,
    UrlPath(token): UrlPath<String>,
) -> Response {
    if !allowed(&server, &token) {
        return refused();
    }
    let body = serde_json::to_string(&overview(&server)).unwrap_or_else(|_| "{}".into());
    ([(header::CONTENT_TYPE, "application/json"), (header::CACHE_CONTROL, "no-store")], body)
        .into_response()
}

pub(super) async fn page(
    State(server): State<Arc<Server>>,
    UrlPath(token): UrlPath<String>,
) -> Response {
    if !allowed(&server, &token) {
        return refused();
    }
    super::routes::html_page(PAGE, &PAGE_POLICY)
}

/// Every participant's folder, as `participants/<id>/...` in one tar file.
pub(super) async fn archive(
    State(server): State<Arc<Server>>,
    UrlPath(token): UrlPath<String>,
) -> Response {
    if !allowed(&server, &token) {
        return refused();
    }
    let dir = server.out.join("participants");
    let study = server.out.join("study.toml");
    let table = csv(&overview(&server));
    let built = tokio::task::spawn_blocking(move || -> std::io::Result<Vec<u8>> {
        let mut tar = tar::Builder::new(Vec::new());
        tar.follow_symlinks(false);
        if study.is_file() {
            tar.append_path_with_name(&study, "study.toml")?;
        }
        let mut header = tar::Header::new_gnu();
        header.set_size(table.len() as u64);
        header.set_mode(0o644);
        header.set_mtime(super::participant::unix_now());
        header.set_cksum();
        tar.append_data(&mut header, "participants.csv", table.as_bytes())?;
        if dir.is_dir() {
            tar.append_dir_all("participants", &dir)?;
        }
        tar.into_inner()
    })
    .await;
    match built {
        Ok(Ok(bytes)) => (
            [
                (header::CONTENT_TYPE, "application/x-tar"),
                (header::CONTENT_DISPOSITION, "attachment; filename=\"mirl-logs.tar\""),
            ],
            bytes,
        )
            .into_response(),
        Ok(Err(e)) => (StatusCode::INTERNAL_SERVER_ERROR, format!("could not pack the logs: {e}"))
            .into_response(),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, format!("could not pack the logs: {e}"))
            .into_response(),
    }
}

/// Its content security policy, hashed once.
static PAGE_POLICY: std::sync::LazyLock<String> =
    std::sync::LazyLock::new(|| super::routes::content_policy(PAGE));

const PAGE: &str = r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>mirl study: researcher</title>
<style>
 [hidden] { display: none !important; }
 body { font-family: system-ui, sans-serif; margin: 16px; background: #16181d; color: #e8e8e8; }
 table { border-collapse: collapse; } td, th { padding: 4px 10px; border-bottom: 1px solid #333; text-align: left; vertical-align: top; }
 a { color: #7aa2ff; }
 #lost { background: #5c2b28; padding: 8px 12px; border-radius: 6px; }
 .error { color: #ff8a80; }
 .answers { max-width: 28em; white-space: pre-wrap; }
 .wide { overflow-x: auto; }
</style></head><body>
<h1>Participants</h1>
<p id="lost" role="alert" hidden></p>
<p><a id="download" href="">Download every log (tar)</a> · <a id="csv" href="">Download this table (CSV)</a></p>
<p id="assigned"></p>
<div class="wide"><table><thead><tr><th>participant</th><th>link</th><th>stage</th><th>condition</th><th>connected</th>
<th>signals</th><th>steps</th><th>minutes</th><th>signals / min</th><th title="what the robot estimates it would reach if teaching stopped now: about, at least (9 chances in 10)">if stopped now</th><th>last active</th><th>problem</th><th title="how much they said they like each fruit, before teaching and at the end">stated</th><th>answers</th></tr></thead>
<tbody id="rows"></tbody></table></div>
<script>
"use strict";
const base = location.pathname;
document.getElementById("download").href = base + "/logs.tar";
document.getElementById("csv").href = base + "/participants.csv";
let lastGood = null;
function ago(unix) {
  if (unix === null || unix === undefined) return "–";
  const s = Math.max(0, Date.now() / 1000 - unix);
  return s < 60 ? "just now" : s < 3600 ? `${Math.floor(s / 60)} min ago` : new Date(unix * 1000).toLocaleString();
}
function show(o) {
  const rows = document.getElementById("rows");
  rows.replaceChildren();
  for (const p of o.participants) {
    const tr = document.createElement("tr");
    const cell = (text, className) => { const td = document.createElement("td"); td.textContent = text; if (className) td.className = className; tr.append(td); return td; };
    cell(p.id);
    const link = document.createElement("a"); link.href = location.origin + p.link; link.textContent = "link";
    cell("").append(link);
    cell(p.stage ?? "not started"); cell(p.condition ?? "–"); cell(p.connected ? "yes" : "no");
    cell(p.signals); cell(p.steps); cell(p.minutes.toFixed(1));
    cell(p.signals_per_minute === null ? "–" : p.signals_per_minute.toFixed(1));
    const e = p.stop_estimate;
    cell(e ? `about ${Math.round(100 * e.median)} %, at least ${Math.round(100 * e.at_least)} %` : "–", "estimate");
    cell(ago(p.last_active));
    cell(p.error ? "⚠ " + p.error : "", p.error ? "error" : "");
    const said = (given) => given ? p.stated.fruit_types.map((k, i) => `${k}: ${given.labels[i]}`).join(", ") : "–";
    cell(p.stated ? `before: ${said(p.stated.before)}\nafter: ${said(p.stated.after)}` : "–", "answers");
    cell(p.answers ? Object.entries(p.answers).map(([k, v]) => `${k}: ${v}`).join("\n") : "–", "answers");
    rows.append(tr);
  }
  document.getElementById("assigned").textContent = o.conditions.length
    ? "Assigned: " + o.conditions.map((c, i) => `${c} ${o.assigned[i]}`).join(", ")
      + "; holding a place (finished, or in the study and not away too long): "
      + o.conditions.map((c, i) => `${c} ${o.holding[i]}`).join(", ") : "";
}
async function refresh() {
  const lost = document.getElementById("lost");
  try {
    const r = await fetch(base + "/status.json", { cache: "no-store" });
    if (!r.ok) throw new Error(`the server answered ${r.status}`);
    const o = await r.json();
    lastGood = new Date(); lost.hidden = true; show(o);
  } catch (e) {
    lost.textContent = "Lost contact with the server" + (lastGood ? ` at ${lastGood.toLocaleTimeString()}` : "")
      + ": the table below is as it was then. Is mirl serve still running?";
    lost.hidden = false;
  }
}
refresh(); setInterval(refresh, 2000);
</script></body></html>
"#;
