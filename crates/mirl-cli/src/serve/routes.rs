//! What each address answers: the page (with its content policy), a
//! participant's page by their link, and the websocket that carries their
//! session, each message held to the limits before it reaches their thread.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};

use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path as UrlPath, State};
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use futures_util::{SinkExt, StreamExt};

use super::*;
use crate::serve::participant::{Inbound, Outgoing};
use crate::serve::protocol::{FromPage, MAX_MESSAGE_BYTES, ToPage};

/// The page, compiled in.
pub(super) const PAGE: &str = include_str!("page.html");

/// Its content security policy, hashed once.
static PAGE_POLICY: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| content_policy(PAGE));

pub(super) async fn home() -> Html<&'static str> {
    Html(
        "<!doctype html><meta charset=utf-8><title>mirl</title>\
         <p>This is a mirl study server. Join with the link you were given.</p>",
    )
}

pub(super) fn not_found() -> Response {
    (StatusCode::NOT_FOUND, "No such participant: check the link you were given.").into_response()
}

pub(super) async fn page(
    State(server): State<Arc<Server>>,
    UrlPath(token): UrlPath<String>,
) -> Response {
    if server.participant(&token).is_none() {
        return not_found();
    }
    html_page(PAGE, &PAGE_POLICY)
}

/// A page of ours with its safety headers: not cached, no referrer, not
/// framed by another site, and only its own script and connections
/// (`policy`, its [`content_policy`], allows the inline script by its hash).
pub(super) fn html_page(page: &'static str, policy: &str) -> Response {
    let mut response = (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
            (header::REFERRER_POLICY, "no-referrer"),
            (header::X_FRAME_OPTIONS, "DENY"),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        page,
    )
        .into_response();
    if let Ok(value) = header::HeaderValue::from_str(policy) {
        response.headers_mut().insert(header::CONTENT_SECURITY_POLICY, value);
    }
    response
}

/// The content security policy of `page`: its inline scripts by sha256.
pub(super) fn content_policy(page: &str) -> String {
    let mut scripts = String::new();
    let mut rest = page;
    while let Some(start) = rest.find("<script>") {
        let body = &rest[start + "<script>".len()..];
        let Some(end) = body.find("</script>") else { break };
        let digest = mirl::session::log::sha256(&body.as_bytes()[..end]);
        scripts.push_str(&format!(" 'sha256-{}'", base64(&digest)));
        rest = &body[end..];
    }
    format!(
        "default-src 'none'; script-src{scripts}; style-src 'unsafe-inline'; connect-src 'self'; \
         img-src 'self' data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    )
}

/// Standard base64 with padding (for the policy's hashes).
pub(super) fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = u32::from(b[0]) << 16 | u32::from(b[1]) << 8 | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(char::from(ALPHABET[(n >> (18 - 6 * i) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

pub(super) async fn socket(
    State(server): State<Arc<Server>>,
    UrlPath(token): UrlPath<String>,
    upgrade: WebSocketUpgrade,
) -> Response {
    let Some(p) = server.participant(&token).cloned() else {
        return not_found();
    };
    let Some(inbox) = server.inbox(&p) else {
        return (StatusCode::SERVICE_UNAVAILABLE, "the participant's session could not start")
            .into_response();
    };
    let conn = server.connections.fetch_add(1, Ordering::Relaxed);
    let limits = Limits {
        largest: server
            .study
            .as_deref()
            .map_or(MAX_MESSAGE_BYTES, |s| protocol::answers_limit(s, &server.fruit_types)),
        started: server.started,
    };
    let transport = protocol::transport_limit(limits.largest);
    upgrade
        .max_message_size(transport)
        .max_frame_size(transport)
        .on_upgrade(move |ws| connection(ws, p, inbox, conn, limits))
}

/// What a connection holds its page's messages to.
#[derive(Clone, Copy)]
pub(super) struct Limits {
    /// The largest message taken (answers may be this large; others 1 KiB).
    pub(super) largest: usize,
    /// The server's start (the rate limit's clock).
    pub(super) started: Instant,
}

/// One page's connection: its messages in, the session's out. It ends
/// when the page closes, or when the session lets go of it (another page
/// took over, or the server stops): then the page gets a close frame.
pub(super) async fn connection(
    ws: WebSocket,
    participant: Arc<Participant>,
    inbox: Sender<Inbound>,
    conn: u64,
    limits: Limits,
) {
    let (mut sink, mut stream) = ws.split();
    let (out, mut outgoing) = tokio::sync::mpsc::unbounded_channel::<Outgoing>();
    // The connection's own word to its page (a message too large to read)
    // goes through a weak sender, so the writer ends when the session
    // drops the strong one.
    let own = out.downgrade();
    if inbox.send(Inbound::Connected { conn, out }).is_err() {
        return;
    }
    let mut writer = tokio::spawn(async move {
        let reason = loop {
            match outgoing.recv().await {
                Some(Outgoing::Text(text)) => {
                    if sink.send(Message::Text(text.into())).await.is_err() {
                        return;
                    }
                }
                Some(Outgoing::Close { code, reason }) => break Some((code, reason)),
                None => break None,
            }
        };
        let (code, reason) = reason.unwrap_or((1000, "the session went on elsewhere".into()));
        let frame = CloseFrame { code, reason: reason.into() };
        let _ = sink.send(Message::Close(Some(frame))).await;
        let _ = sink.close().await;
    });
    let refuse = |why: String| {
        let _ = inbox.send(Inbound::Refused { conn, why });
    };
    loop {
        let message = tokio::select! {
            _ = &mut writer => break,
            message = stream.next() => message,
        };
        let text = match message {
            Some(Ok(Message::Text(text))) => text,
            Some(Ok(Message::Close(_))) | None => break,
            Some(Ok(Message::Binary(_))) => {
                refuse("send text (JSON) messages, not binary ones".into());
                continue;
            }
            Some(Ok(_)) => continue,
            Some(Err(e)) => {
                // Unreadable (over the transport's limit, or not websocket):
                // the page is told, and the connection closes.
                if let Some(own) = own.upgrade() {
                    let message = format!("the connection could not read a message ({e})");
                    let _ = own.send(Outgoing::Text(ToPage::Error { message }.to_text()));
                    let reason = "message too large or unreadable".into();
                    let _ = own.send(Outgoing::Close { code: 1009, reason });
                }
                let _ = tokio::time::timeout(Duration::from_secs(2), &mut writer).await;
                break;
            }
        };
        let allowed = participant
            .limit
            .lock()
            .map(|mut l| l.allow(limits.started.elapsed().as_secs_f64()))
            .unwrap_or(false);
        if !allowed {
            refuse("too many messages: this one was dropped".into());
            continue;
        }
        let inbound = match FromPage::parse_within(text.as_str(), limits.largest) {
            Ok(message) => Inbound::Message { conn, message },
            Err(why) => Inbound::Refused { conn, why },
        };
        if inbox.send(inbound).is_err() {
            break;
        }
    }
    let _ = inbox.send(Inbound::Disconnected { conn });
    writer.abort();
}
