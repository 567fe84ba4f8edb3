//! One simulated participant at the real server: a websocket client that
//! consents, reads the frames, judges them as its person would, answers the
//! questionnaire, and reports what the server said.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use futures_util::{SinkExt, StreamExt};
use mirl::base::streams::Stream;
use mirl::people::person::{Person, PersonSeeds};
use mirl::people::teacher::Transition;
use mirl::study::design::Study;
use mirl_env::{Cell, Env, FruitWorld, Layout, Task, WorldConfig};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use super::*;

/// What a participant's client saw happen.
#[derive(Debug, Clone, Default)]
pub struct ClientReport {
    pub signals: u64,
    pub frames: u64,
    /// Errors the server sent back (none expected).
    pub errors: Vec<String>,
    /// Teaching messages refused because they crossed the session's end
    /// on the wire (a real page's do too): counted, not failures.
    pub late: u64,
}

/// A rehearsal client: the participant of `token` goes through the study
/// at `address`, as their page would.
pub async fn client(
    address: String,
    token: String,
    who: Participant,
    study: Study,
    worlds: Vec<WorldConfig>,
    seed: u64,
) -> Result<ClientReport> {
    let id = who.id();
    let (mut socket, _) = tokio_tungstenite::connect_async(format!("ws://{address}/ws/{token}"))
        .await
        .with_context(|| format!("{id} could not connect to {address}"))?;
    let start = Instant::now();
    let clock = move || start.elapsed().as_secs_f64();
    let text = |v: Value| Message::Text(v.to_string().into());
    let stream = |part| Stream::RehearsalParticipant { participant: who.index, part }.seed(seed);
    let seeds = PersonSeeds { judge: stream(1), faults: stream(2), judge_moves: false };
    let mut person: Box<dyn Person> = who.person.build(&who.weights, seeds)?;
    let step_seconds = who.person.faults().step_seconds;
    let mut answers_rng = Pcg64Mcg::seed_from_u64(stream(3));
    let scale = study.stated.clone().unwrap_or_default();
    // What they stated with the instructions (when the form asked), said
    // again with the questionnaire.
    let mut stated: Option<BTreeMap<String, String>> = None;
    let mut world: Option<FruitWorld> = None;
    let mut report = ClientReport::default();
    // Whether the session ended (the server's `finished`).
    let mut over = false;
    // Signals due: (page time, value).
    let mut due: Vec<(f64, f32)> = Vec::new();
    socket.send(text(json!({"type": "hello", "t": 0.0}))).await?;
    loop {
        let wake = due.iter().map(|d| d.0).fold(f64::INFINITY, f64::min);
        let wait = if wake.is_finite() { (wake - clock()).max(0.0) } else { 60.0 };
        let message = match tokio::time::timeout(Duration::from_secs_f64(wait), socket.next()).await
        {
            Ok(Some(Ok(Message::Text(t)))) => Some(serde_json::from_str::<Value>(t.as_str())?),
            Ok(Some(Ok(_))) => None,
            Ok(Some(Err(e))) => bail!("{id}: the connection failed: {e}"),
            Ok(None) => bail!("{id}: the server closed the connection"),
            Err(_) if wake.is_finite() => None,
            Err(_) => bail!("{id}: nothing from the server for a minute"),
        };
        let now = clock();
        for (_, value) in due.iter().filter(|d| d.0 <= now) {
            let value = if *value > 0.0 { 1 } else { -1 };
            socket.send(text(json!({"type": "signal", "value": value, "t": now}))).await?;
            report.signals += 1;
        }
        due.retain(|d| d.0 > now);
        let Some(m) = message else { continue };
        match m["type"].as_str().unwrap_or_default() {
            "stage" => match m["stage"].as_str().unwrap_or_default() {
                "consent" => socket.send(text(json!({"type": "consent", "agree": true}))).await?,
                "instructions" => {
                    stated = stated_for(&m, &scale, &who.weights, &id)?;
                    let start = match &stated {
                        Some(s) => json!({"type": "start", "stated": s}),
                        None => json!({"type": "start"}),
                    };
                    socket.send(text(start)).await?;
                }
                "questionnaire" => {
                    let answers = answer(&study.questions, &mut answers_rng);
                    let mut message = json!({"type": "answers", "answers": answers});
                    if let Some(s) = &stated {
                        message["stated"] = json!(s);
                    }
                    socket.send(text(message)).await?;
                }
                "done" => break,
                _ => {}
            },
            "welcome" => {
                let config = worlds
                    .iter()
                    .find(|w| {
                        json!(w.fruit_types) == m["fruit_types"]
                            && json!(w.width) == m["width"]
                            && json!(w.height) == m["height"]
                    })
                    .cloned()
                    .with_context(|| format!("{id}: no condition's world is the one served"))?;
                let k = config.fruit_type_count();
                let task = Task::new("rehearsal", who.weights.clone(), who.weights.clone(), k)?;
                world = Some(FruitWorld::new(&config, &task)?);
            }
            "frame" if over => {}
            "frame" => {
                report.frames += 1;
                let frame = m["frame"].as_u64().unwrap_or(0);
                socket
                    .send(text(json!({"type": "shown", "frame": frame, "t": now, "received": now})))
                    .await?;
                let robot = cell(&m["robot"]);
                if let Some(index) = m["step"].as_u64() {
                    let picked = m["picked"].as_u64().map(|k| k as usize);
                    let step = Transition {
                        copy: 0,
                        // A page sees where the robot went, not the action.
                        action: if picked.is_some() { 4 } else { 0 },
                        picked,
                        env_reward: picked.and_then(|k| who.weights.get(k).copied()).unwrap_or(0.0),
                        moved_to: robot,
                    };
                    if let Some(signal) = person.watch(index, &step) {
                        let delay = (signal.time - index as f64 * step_seconds).max(0.0);
                        due.push((now + delay, signal.value));
                    }
                }
                // What they see now is the world before the next step.
                if let (Some(w), Some(agent)) = (&mut world, robot)
                    && person.watches_world()
                {
                    let fruits = m["fruits"]
                        .as_array()
                        .map(|fs| {
                            fs.iter()
                                .filter_map(|f| {
                                    Some((
                                        Cell(f[0].as_u64()? as u32, f[1].as_u64()? as u32),
                                        f[2].as_u64()? as usize,
                                    ))
                                })
                                .collect()
                        })
                        .unwrap_or_default();
                    let mut obs = vec![0.0; w.observation_len()];
                    let layout = Layout { agent, fruits };
                    // A layout the world refuses (checked in full) shows nothing.
                    if w.reset_to(&layout, &mut obs).is_err() {
                        continue;
                    }
                    person.before_step(0, w);
                }
            }
            "finished" => {
                over = true;
                due.clear();
            }
            "error" if over => report.late += 1,
            "error" => report.errors.push(m["message"].as_str().unwrap_or_default().to_string()),
            _ => {}
        }
    }
    let _ = socket.close(None).await;
    Ok(report)
}
