//! What the `mirl serve` tests share: the repository, scratch folders and a
//! small pre-trained robot, and the server itself.

// Each test file is its own crate and uses a part of this.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// An empty folder of the temp dir, `mirl-<name>-<pid>`.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mirl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small pre-trained robot (the smoke config's budget) in `dir/model/`.
pub fn model(dir: &Path) -> PathBuf {
    pretrained(dir, "configs/smoke.toml")
}

/// A small robot pre-trained for any preference (the personalise smoke
/// config's), whose sessions learn by `infer`, in `dir/model/`.
pub fn any_preference_model(dir: &Path) -> PathBuf {
    pretrained(dir, "configs/personalise-smoke.toml")
}

fn pretrained(dir: &Path, config: &str) -> PathBuf {
    let out = dir.join("model");
    let status = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["pretrain", "--quiet", "--config", config, "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    out.join("pretrain.safetensors")
}

/// A `mirl serve` child on a free port, killed when dropped.
pub struct Served {
    pub child: std::process::Child,
    /// `127.0.0.1:<port>`.
    pub address: String,
    /// `(id, token)` per participant, in order.
    pub links: Vec<(String, String)>,
    /// The researcher's token.
    pub researcher: String,
    /// What it printed after the links.
    pub later: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
}

impl Served {
    /// Participant `i`'s link.
    pub fn url(&self, i: usize) -> String {
        format!("http://{}/p/{}", self.address, self.links[i].1)
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `mirl serve --port 0 --participants n ARGS --out OUT`; reads the
/// address and the links it prints.
pub fn serve(args: &[&str], out: &Path, participants: usize) -> Served {
    use std::io::{BufRead, BufReader};
    let mut child = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["serve", "--port", "0", "--participants", &participants.to_string()])
        .args(args)
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    let address = first.rsplit("http://").next().unwrap().to_string();
    let mut token_line = || {
        let line = lines.next().unwrap().unwrap();
        let (id, link) = line.trim().split_once(": ").unwrap();
        (id.to_string(), link.rsplit('/').next().unwrap().to_string())
    };
    let links: Vec<(String, String)> = (0..participants).map(|_| token_line()).collect();
    let (who, researcher) = token_line();
    assert_eq!(who, "researcher");
    // Keep reading stdout so the server never blocks on a full pipe.
    let later = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let kept = later.clone();
    std::thread::spawn(move || {
        for line in lines.map_while(Result::ok) {
            kept.lock().unwrap().push(line);
        }
    });
    Served { child, address, links, researcher, later }
}

/// What a GET answered.
pub struct Reply {
    pub status: u16,
    /// Header names lower-cased.
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Reply {
    /// A header's value (empty when absent).
    pub fn header(&self, name: &str) -> String {
        self.headers.iter().find(|(k, _)| k == name).map(|(_, v)| v.clone()).unwrap_or_default()
    }

    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).to_string()
    }
}

/// A GET of `path` at `address`: the body is `Content-Length` long when
/// the reply says so (DevTools keeps its connection open), else read to
/// the end.
pub fn http_get(address: &str, path: &str) -> Reply {
    use std::io::{BufRead, BufReader, Read, Write};
    let stream = std::net::TcpStream::connect(address).unwrap();
    stream.set_read_timeout(Some(std::time::Duration::from_secs(10))).unwrap();
    let mut reader = BufReader::new(stream);
    write!(reader.get_mut(), "GET {path} HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n")
        .unwrap();
    let mut status_line = String::new();
    reader.read_line(&mut status_line).unwrap();
    let status = status_line.split_whitespace().nth(1).unwrap().parse().unwrap();
    let mut headers = Vec::new();
    loop {
        let mut line = String::new();
        reader.read_line(&mut line).unwrap();
        let line = line.trim_end();
        if line.is_empty() {
            break;
        }
        if let Some((name, value)) = line.split_once(':') {
            headers.push((name.trim().to_lowercase(), value.trim().to_string()));
        }
    }
    let length = headers.iter().find(|(k, _)| k == "content-length").map(|(_, v)| v.parse());
    let mut body = Vec::new();
    match length {
        Some(Ok(n)) => {
            body.resize(n, 0);
            reader.read_exact(&mut body).unwrap();
        }
        _ => {
            reader.read_to_end(&mut body).unwrap();
        }
    }
    Reply { status, headers, body }
}
