//! What the server keeps safe: the links file private and its pages not
//! framed, one server to a folder, a closed pipe survived, the researcher's
//! view rebuilt from the logs.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use serde_json::{Value, json};

use super::*;
use crate::support::{http_get, model, repo, scratch};

#[cfg(unix)]
#[test]
fn the_links_file_is_private_and_pages_may_not_be_framed() {
    // Issue 24: participants.json was 0644 (every token readable by any
    // local user), and no page said it may not be framed.
    use std::os::unix::fs::PermissionsExt as _;
    let dir = scratch("serve-secrets");
    let model = model(&dir);
    let out = dir.join("run");
    let registry = out.join("participants.json");
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    {
        let served = serve(&model, &out, 1, &[]);
        assert_eq!(mode(&registry), 0o600);
        let token = &served.links[0].1;
        for path in [format!("/p/{token}"), format!("/r/{}", served.researcher)] {
            let reply = http_get(&served.address, &path);
            assert_eq!(reply.header("x-frame-options"), "DENY", "{path}");
            let policy = reply.header("content-security-policy");
            for part in ["frame-ancestors 'none'", "script-src 'sha256-", "default-src 'none'"] {
                assert!(policy.contains(part), "{path}: {policy}");
            }
        }
    }
    // Written by an older mirl at 0644: made private at the next start.
    std::fs::set_permissions(&registry, std::fs::Permissions::from_mode(0o644)).unwrap();
    let _served = serve(&model, &out, 1, &[]);
    assert_eq!(mode(&registry), 0o600);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_second_server_on_a_folder_and_a_folder_it_cannot_write_are_refused_at_start() {
    // Issue 24: a second server on the same --out started; a read-only
    // --out was found only when a participant consented.
    let dir = scratch("serve-lock");
    let model = model(&dir);
    let out = dir.join("run");
    let _first = serve(&model, &out, 1, &[]);
    let second = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["serve", "--port", "0", "--model", model.to_str().unwrap(), "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!second.status.success());
    let said = String::from_utf8_lossy(&second.stderr);
    assert!(said.contains("another mirl serve is running on"), "{said}");
    // A folder where participants' folders cannot be made (a file is in
    // the way: root may write anywhere, so no read-only mode is used).
    let blocked = dir.join("blocked");
    std::fs::create_dir_all(&blocked).unwrap();
    std::fs::write(blocked.join("participants"), "in the way").unwrap();
    let refused = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["serve", "--port", "0", "--model", model.to_str().unwrap(), "--out"])
        .arg(&blocked)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let said = String::from_utf8_lossy(&refused.stderr);
    assert!(said.contains("cannot write in") && said.contains("participants"), "{said}");
    assert!(!said.contains("checkpoint"), "{said}");
    std::fs::remove_dir_all(dir).ok();
}

#[cfg(unix)]
#[test]
fn a_closed_output_pipe_does_not_stop_the_server() {
    // Issue 24: `mirl serve ... | head -2` panicked on the broken pipe.
    use std::io::{BufRead, BufReader};
    let dir = scratch("serve-pipe");
    let model = model(&dir);
    let mut child = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["serve", "--port", "0", "--participants", "3", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(dir.join("run"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    let address = first.rsplit("http://").next().unwrap().to_string();
    drop(lines);
    // It still serves; SIGTERM makes it print (to the closed pipe) and stop.
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(http_status(&address, "/"), 200);
    let term = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(term.success());
    let done = child.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&done.stderr);
    assert!(done.status.success(), "{:?}: {said}", done.status);
    assert!(!said.contains("panicked"), "{said}");
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_researcher_sees_every_participant_from_the_logs_after_restarts() {
    // Issue 24: after a restart, signals, steps and minutes showed 0 until
    // each participant came back; those who had finished stayed at 0.
    let dir = scratch("serve-researcher");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 1.0\n\
                [[study.conditions]]\nname = \"calm\"\nmodel = {model}\nspeed = 10.0\n\
                [[study.questions]]\nid = \"comment\"\ntext = \"Anything?\"\nkind = \"text\"\n";
    let (mut served, out) = serve_study(&dir, &model, body, 2);
    let (id, token) = served.links[0].clone();
    let (mut socket, mut clock, mut shown) = into_session(&served.address, &token).await;
    for value in [1, -1, 1] {
        until(&mut socket, "frame", &mut clock, &mut shown).await;
        send(&mut socket, json!({"type": "signal", "value": value, "t": clock})).await;
        until(&mut socket, "ack", &mut clock, &mut shown).await;
    }
    tokio::time::sleep(Duration::from_millis(1200)).await;
    send(&mut socket, json!({"type": "finish"})).await;
    until(&mut socket, "finished", &mut clock, &mut shown).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "questionnaire");
    let comment = "a, \"quoted\"\nline";
    send(&mut socket, json!({"type": "answers", "answers": {"comment": comment}})).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "done");
    drop(socket);
    let researcher = served.researcher.clone();
    let before: Value = serde_json::from_str(
        &http_get(&served.address, &format!("/r/{researcher}/status.json")).text(),
    )
    .unwrap();
    let row = |o: &Value| o["participants"][0].clone();
    assert_eq!(row(&before)["signals"], 3);
    // Killed twice, restarted twice: the row is the same, from the logs.
    for _ in 0..2 {
        served.child.kill().unwrap();
        served.child.wait().unwrap();
        let study = dir.join("study.toml");
        served = serve(&model, &out, 2, &["--study", study.to_str().unwrap()]);
        let after: Value = serde_json::from_str(
            &http_get(&served.address, &format!("/r/{researcher}/status.json")).text(),
        )
        .unwrap();
        let (b, a) = (row(&before), row(&after));
        for field in ["stage", "condition", "signals", "steps", "answers", "link"] {
            assert_eq!(a[field], b[field], "{field}: {a} against {b}");
        }
        assert!((a["minutes"].as_f64().unwrap() - b["minutes"].as_f64().unwrap()).abs() < 1e-9);
        assert!(a["minutes"].as_f64().unwrap() > 0.0, "{a}");
        assert!(a["last_active"].as_u64().is_some(), "{a}");
        assert_eq!(a["link"], format!("/p/{token}"));
        assert_eq!(row(&after)["condition"], "calm");
    }
    // The table as CSV, quoted where it must be; the archive holds the
    // study file and the table.
    let csv = http_get(&served.address, &format!("/r/{researcher}/participants.csv")).text();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("participant,link,stage,condition"), "{header}");
    assert!(header.ends_with("answer_comment"), "{header}");
    assert!(csv.contains(&format!("{id},/p/{token},done,calm,false,3,")), "{csv}");
    assert!(csv.contains("\"a, \"\"quoted\"\"\nline\""), "{csv}");
    let progress =
        std::fs::read_to_string(out.join("participants").join(&id).join("progress.json")).unwrap();
    assert!(progress.contains("\"condition_name\": \"calm\""), "{progress}");
    let tar = Command::new("tar")
        .arg("-tf")
        .arg("-")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let bytes = http_get(&served.address, &format!("/r/{researcher}/logs.tar")).body;
    let mut tar = tar;
    {
        use std::io::Write;
        tar.stdin.take().unwrap().write_all(&bytes).unwrap();
    }
    let names = String::from_utf8(tar.wait_with_output().unwrap().stdout).unwrap();
    for name in ["study.toml", "participants.csv", "participants/p-001/answers.json"] {
        assert!(names.lines().any(|l| l == name), "{name} not in {names}");
    }
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}
