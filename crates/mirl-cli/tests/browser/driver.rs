//! Headless Chromium driven over the DevTools protocol: open a page, run
//! script in it, read what is visible (computed style), type, click, size
//! the window as a phone or a desktop.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use super::*;

pub(crate) struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(crate) fn chromium() -> String {
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        if Command::new(name).arg("--version").output().is_ok_and(|o| o.status.success()) {
            return name.to_string();
        }
    }
    panic!(
        "these tests need headless Chromium: install it (Debian/Ubuntu: \
         `sudo apt-get install chromium`), as .ci/run does"
    );
}

/// One browser page under the DevTools protocol.
pub(crate) struct Browser {
    pub(super) _process: Killed,
    pub(super) socket: Socket,
    pub(super) next_id: u64,
}

impl Browser {
    /// A headless Chromium of `width x height` CSS pixels, on its blank page.
    pub(crate) async fn open(profile: &Path, width: u32, height: u32) -> Self {
        let mut child = Command::new(chromium())
            .args([
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--remote-debugging-port=0",
                &format!("--window-size={width},{height}"),
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg("about:blank")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(url) = line.strip_prefix("DevTools listening on ") {
                    let _ = tx.send(url.to_string());
                }
            }
        });
        let browser_url = rx.recv_timeout(Duration::from_secs(30)).expect("Chromium started");
        let port = browser_url.split(':').nth(2).unwrap().split('/').next().unwrap().to_string();
        // The page's own endpoint, from the list of targets.
        let list = http_get(&format!("127.0.0.1:{port}"), "/json/list");
        let targets: Value = serde_json::from_str(&list).unwrap();
        let page = targets
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["type"] == "page")
            .expect("a page target")["webSocketDebuggerUrl"]
            .as_str()
            .unwrap()
            .to_string();
        let (socket, _) = tokio_tungstenite::connect_async(page).await.unwrap();
        let mut browser = Self { _process: Killed(child), socket, next_id: 0 };
        browser.call("Page.enable", json!({})).await;
        browser.resize(width, height).await;
        browser
    }

    /// A screen of `width` x `height` (a phone's below 600 wide).
    pub(crate) async fn resize(&mut self, width: u32, height: u32) {
        let metrics = json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": width < 600});
        self.call("Emulation.setDeviceMetricsOverride", metrics).await;
    }

    pub(crate) async fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let message = json!({"id": id, "method": method, "params": params});
        self.socket.send(Message::Text(message.to_string().into())).await.unwrap();
        loop {
            let reply = tokio::time::timeout(Duration::from_secs(30), self.socket.next())
                .await
                .expect("Chromium answered")
                .unwrap()
                .unwrap();
            if let Message::Text(text) = reply {
                let v: Value = serde_json::from_str(text.as_str()).unwrap();
                if v["id"] == id {
                    assert!(v.get("error").is_none(), "{method}: {v}");
                    return v["result"].clone();
                }
            }
        }
    }

    pub(crate) async fn eval(&mut self, expression: &str) -> Value {
        let r = self
            .call("Runtime.evaluate", json!({"expression": expression, "returnByValue": true}))
            .await;
        r["result"]["value"].clone()
    }

    /// Waits until `expression` is true in the page.
    pub(crate) async fn until(&mut self, expression: &str) {
        let start = Instant::now();
        while self.eval(expression).await != json!(true) {
            assert!(start.elapsed() < Duration::from_secs(30), "the page never had {expression}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    pub(crate) async fn key(&mut self, key: &str, code: &str, key_code: u32) {
        for kind in ["keyDown", "keyUp"] {
            let text = if key.len() == 1 && kind == "keyDown" { key } else { "" };
            let params = json!({"type": kind, "key": key, "code": code, "text": text,
                                "windowsVirtualKeyCode": key_code});
            self.call("Input.dispatchKeyEvent", params).await;
        }
    }

    /// A real mouse press and release at the middle of element `id`.
    pub(crate) async fn click(&mut self, id: &str) {
        let rect = self
            .eval(&format!(
                "(() => {{ const r = document.getElementById('{id}').getBoundingClientRect(); \
                 return [r.x + r.width / 2, r.y + r.height / 2]; }})()"
            ))
            .await;
        let (x, y) = (rect[0].as_f64().unwrap(), rect[1].as_f64().unwrap());
        for kind in ["mousePressed", "mouseReleased"] {
            let params = json!({"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1});
            self.call("Input.dispatchMouseEvent", params).await;
        }
    }

    /// Whether element `id` is seen: laid out with a size, and neither it
    /// nor a parent hidden by its computed style (not by attributes).
    pub(crate) async fn visible(&mut self, id: &str) -> bool {
        self.eval(&format!(
            "(() => {{ const e = document.getElementById('{id}'); if (!e) return false; \
             const s = getComputedStyle(e); if (s.display === 'none' || s.visibility === 'hidden') \
             return false; const r = e.getBoundingClientRect(); return r.width > 0 && r.height > 0; }})()"
        ))
        .await
            == json!(true)
    }

    /// Which of `ids` are seen, as `id=true/false` (for messages).
    pub(crate) async fn seen(&mut self, ids: &[&str]) -> Vec<(String, bool)> {
        let mut out = Vec::new();
        for id in ids {
            out.push(((*id).to_string(), self.visible(id).await));
        }
        out
    }

    /// Types `text` as a person would: key presses for ASCII (so the
    /// page's key handler sees n, y and space), the input method's text for
    /// the rest (é, —).
    pub(crate) async fn type_text(&mut self, text: &str) {
        for ch in text.chars() {
            if ch == ' ' {
                self.key(" ", "Space", 32).await;
            } else if ch.is_ascii_alphabetic() {
                let upper = ch.to_ascii_uppercase();
                self.key(&ch.to_string(), &format!("Key{upper}"), u32::from(upper)).await;
            } else if ch.is_ascii_graphic() {
                self.key(&ch.to_string(), "", 0).await;
            } else {
                self.call("Input.insertText", json!({"text": ch.to_string()})).await;
            }
        }
    }

    pub(crate) async fn screenshot(&mut self, path: &Path) {
        let shot = self.call("Page.captureScreenshot", json!({"format": "png"})).await;
        let bytes = base64(shot["data"].as_str().unwrap());
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "a PNG");
        std::fs::write(path, bytes).unwrap();
    }
}
