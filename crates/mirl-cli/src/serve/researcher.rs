//! The researcher's page, behind its token: who is taking part, how far
//! they are, their signals per minute, and every participant's folder (log,
//! robot, answers, delays) as one archive.

use std::sync::Arc;

use axum::extract::{Path as UrlPath, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use super::Server;
use super::participant::Status;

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
}

fn overview(server: &Server) -> Overview {
    let participants = server
        .participants
        .iter()
        .map(|p| {
            let status = p.status.lock().map(|s| s.clone()).unwrap_or_default();
            let signals_per_minute =
                (status.minutes > 0.0).then(|| status.signals as f64 / status.minutes);
            Row { id: p.entry.id.clone(), status, signals_per_minute }
        })
        .collect();
    let conditions: Vec<String> = server
        .study
        .as_ref()
        .map(|s| s.conditions.iter().map(|c| c.name.clone()).collect())
        .unwrap_or_default();
    let assigned = server.roster.assigned(conditions.len());
    let holding = server.study.as_ref().map(|s| server.roster.holding(s)).unwrap_or_default();
    Overview { participants, conditions, assigned, holding }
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
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
            (header::REFERRER_POLICY, "no-referrer"),
        ],
        PAGE,
    )
        .into_response()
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
    let built = tokio::task::spawn_blocking(move || -> std::io::Result<Vec<u8>> {
        let mut tar = tar::Builder::new(Vec::new());
        tar.follow_symlinks(false);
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

const PAGE: &str = r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>mirl study: researcher</title>
<style>
 body { font-family: system-ui, sans-serif; margin: 16px; background: #16181d; color: #e8e8e8; }
 table { border-collapse: collapse; } td, th { padding: 4px 10px; border-bottom: 1px solid #333; text-align: left; }
 a { color: #7aa2ff; }
</style></head><body>
<h1>Participants</h1>
<p><a id="download" href="">Download every log (tar)</a></p>
<p id="assigned"></p>
<table><thead><tr><th>participant</th><th>stage</th><th>condition</th><th>connected</th>
<th>signals</th><th>steps</th><th>minutes</th><th>signals / min</th></tr></thead>
<tbody id="rows"></tbody></table>
<script>
"use strict";
const base = location.pathname;
document.getElementById("download").href = base + "/logs.tar";
async function refresh() {
  const r = await fetch(base + "/status.json", { cache: "no-store" });
  const o = await r.json();
  const rows = document.getElementById("rows");
  rows.replaceChildren();
  for (const p of o.participants) {
    const tr = document.createElement("tr");
    const cells = [p.id, p.stage ?? "not started", p.condition ?? "–", p.connected ? "yes" : "no",
      p.signals, p.steps, p.minutes.toFixed(1), p.signals_per_minute === null ? "–" : p.signals_per_minute.toFixed(1)];
    for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.append(td); }
    rows.append(tr);
  }
  document.getElementById("assigned").textContent = o.conditions.length
    ? "Assigned: " + o.conditions.map((c, i) => `${c} ${o.assigned[i]}`).join(", ")
      + "; holding a place (finished, or in the study and not away too long): "
      + o.conditions.map((c, i) => `${c} ${o.holding[i]}`).join(", ") : "";
}
refresh(); setInterval(refresh, 2000);
</script></body></html>
"#;
