//! `mirl study rehearse`: a study run through the real server by simulated
//! participants, before anyone is invited.
//!
//! The server is this binary's `mirl serve --study`, a child process on
//! loopback; each participant is a websocket client in this process that
//! does what a person's page does: opens their link, consents, says how
//! much they like each fruit (their simulated person's true weights, each
//! a point of the study's scale, so what they state is what they want),
//! teaches with timed presses from a person model of mirl's (the
//! `attentive` person by default, or a mix), answers the questionnaire
//! (the same weights again, and a drawn answer to each question) and
//! leaves. Time runs as it would for people (the robots step at the
//! conditions' speeds, in real time), so `--minutes` shortens each
//! session. What it leaves is the folder a real study leaves: `mirl study
//! report` runs on it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use futures_util::{SinkExt, StreamExt};
use mirl::base::streams::Stream;
use mirl::people::person::{Person, PersonSeeds, PersonSpec};
use mirl::people::teacher::Transition;
use mirl_env::{Cell, Env, FruitWorld, Layout, Task, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use mirl::study::design::{Question, QuestionKind, StatedPreferences, Study};

/// Who takes part: their person model and true weights.
#[derive(Debug, Clone)]
pub struct Participant {
    /// Their index (0 for `p-001`).
    pub index: usize,
    pub person: PersonSpec,
    /// Per fruit type of their world, each a point of the study's scale.
    pub weights: Vec<f32>,
}

impl Participant {
    /// Their id in the study (`p-001`, ...), as the server names them.
    pub fn id(&self) -> String {
        crate::serve::participant_id(self.index)
    }
}

/// The simulated participants of a rehearsal: participant i is person
/// `people[i % people.len()]`, their weights drawn per type among the
/// scale's points (their own stream), drawn again until they like
/// something (a person who likes nothing has no best to be a share of).
pub fn participants(
    people: &[PersonSpec],
    scale: &StatedPreferences,
    types: usize,
    n: usize,
    seed: u64,
) -> Result<Vec<Participant>> {
    anyhow::ensure!(!people.is_empty(), "--people names nobody");
    anyhow::ensure!(
        scale.scale.iter().any(|p| p.weight > 0.0),
        "the study's stated-preference scale has no point above 0, so no simulated participant \
         could like anything"
    );
    (0..n)
        .map(|index| {
            let mut rng = Pcg64Mcg::seed_from_u64(
                Stream::RehearsalParticipant { participant: index, part: 0 }.seed(seed),
            );
            let weights = loop {
                let w: Vec<f32> = (0..types)
                    .map(|_| scale.scale[rng.random_range(0..scale.scale.len())].weight)
                    .collect();
                if w.iter().any(|&v| v > 0.0) {
                    break w;
                }
            };
            Ok(Participant { index, person: people[index % people.len()].clone(), weights })
        })
        .collect()
}

/// The label of the scale's point for weight `w` (the nearest; the
/// participants' weights are points, so it is theirs exactly).
fn label_of(scale: &StatedPreferences, w: f32) -> String {
    scale
        .scale
        .iter()
        .min_by(|a, b| (a.weight - w).abs().total_cmp(&(b.weight - w).abs()))
        .map(|p| p.label.clone())
        .unwrap_or_default()
}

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

fn cell(v: &Value) -> Option<Cell> {
    Some(Cell(v.get(0)?.as_u64()? as u32, v.get(1)?.as_u64()? as u32))
}

/// What the participant states at a stage whose form asks (their true
/// weights, each as its label); none when it does not ask.
fn stated_for(
    stage: &Value,
    scale: &StatedPreferences,
    weights: &[f32],
    id: &str,
) -> Result<Option<BTreeMap<String, String>>> {
    let Some(types) = stage["stated"]["fruit_types"].as_array() else {
        return Ok(None);
    };
    anyhow::ensure!(
        types.len() == weights.len(),
        "{id}: the form asks about {} fruit types; the rehearsal drew weights for {}",
        types.len(),
        weights.len()
    );
    Ok(Some(
        types
            .iter()
            .zip(weights)
            .map(|(t, &w)| (t.as_str().unwrap_or_default().to_string(), label_of(scale, w)))
            .collect(),
    ))
}

/// A drawn answer to each question: a scale's 1 to 5, a text's few words.
fn answer(questions: &[Question], rng: &mut Pcg64Mcg) -> BTreeMap<String, String> {
    questions
        .iter()
        .map(|q| {
            let a = match q.kind {
                QuestionKind::Scale => rng.random_range(1..=5).to_string(),
                QuestionKind::Text => "a rehearsal participant".to_string(),
            };
            (q.id.clone(), a)
        })
        .collect()
}

/// The study file the rehearsal serves: `study` (its models resolved) with
/// each session `minutes` long, written to `path`.
pub fn write_study(study: &Study, minutes: Option<f64>, path: &Path) -> Result<PathBuf> {
    #[derive(serde::Serialize)]
    struct File<'a> {
        study: &'a Study,
    }
    let mut study = study.clone();
    if let Some(m) = minutes {
        study.minutes = m;
    }
    // The copy lives elsewhere: its models by absolute paths.
    for c in &mut study.conditions {
        c.model = std::fs::canonicalize(&c.model)
            .with_context(|| format!("could not find the model {}", c.model.display()))?;
    }
    let text = toml::to_string(&File { study: &study }).context("could not write the study")?;
    mirl::robot::checkpoint::write_atomically(path, text.as_bytes())
        .with_context(|| format!("could not write {}", path.display()))?;
    Ok(path.to_path_buf())
}

/// `mirl study rehearse`'s settings.
pub struct Options<'a> {
    pub study: &'a Path,
    pub participants: usize,
    pub out: &'a Path,
    pub people: &'a [String],
    pub minutes: Option<f64>,
    pub seed: u64,
    pub episodes: Option<usize>,
    pub quiet: bool,
}

/// A person model named on the command line.
fn person(name: &str) -> Result<PersonSpec> {
    serde_json::from_value(json!(name)).map_err(|_| {
        let known: Vec<&str> = mirl::people::person::Preset::ALL
            .iter()
            .chain(mirl::people::person::Preset::NOT_THE_MODEL.iter())
            .map(|p| p.name())
            .collect();
        anyhow::anyhow!("--people {name:?} is no person model; use one of {}", known.join(", "))
    })
}

/// Runs the rehearsal, then its report and power estimate.
pub fn rehearse(options: &Options<'_>) -> Result<()> {
    anyhow::ensure!(options.participants >= 1, "--participants must be at least 1");
    if let Some(m) = options.minutes {
        anyhow::ensure!(m.is_finite() && m > 0.0, "--minutes must be a positive number, not {m}");
    }
    let written = crate::written::Written::start();
    let study = Study::load(options.study)?;
    let Some(scale) = study.stated.clone() else {
        bail!(
            "{} asks no stated preferences: add a [study.stated] section (the defaults are a \
             five-point scale), since the report scores each robot by them",
            options.study.display()
        );
    };
    let people = options.people.iter().map(|n| person(n)).collect::<Result<Vec<_>>>()?;
    let worlds = study
        .conditions
        .iter()
        .map(|c| Ok(crate::runs::config_for(&c.model, None)?.world))
        .collect::<Result<Vec<WorldConfig>>>()?;
    let types = worlds[0].fruit_type_count();
    anyhow::ensure!(
        worlds.iter().all(|w| w.fruit_types == worlds[0].fruit_types),
        "the study's conditions are in worlds of different fruit types; a rehearsal draws one \
         set of weights a participant"
    );
    if options.out.join("participants.json").exists() {
        bail!(
            "{} already holds a study: give a new folder to --out (a rehearsal never mixes its \
             participants with another study's)",
            options.out.display()
        );
    }
    std::fs::create_dir_all(options.out)
        .with_context(|| format!("could not make {}", options.out.display()))?;
    let served = write_study(&study, options.minutes, &options.out.join("rehearsal-study.toml"))?;
    let who = participants(&people, &scale, types, options.participants, options.seed)?;
    // Who they were, beside their data: what a twin fit or a check of the
    // report can be held to.
    let truth: Vec<Value> = who
        .iter()
        .map(|p| {
            json!({
                "id": p.id(),
                "person": p.person,
                "weights": p.weights,
            })
        })
        .collect();
    let truth =
        serde_json::to_string_pretty(&json!({ "seed": options.seed, "participants": truth }))?;
    mirl::robot::checkpoint::write_atomically(
        &options.out.join("rehearsal.json"),
        truth.as_bytes(),
    )
    .context("could not write rehearsal.json")?;
    let started = Instant::now();
    let (mut child, address, tokens, _) = crate::serve::bench::start_serving(
        &["--study".as_ref(), served.as_os_str()],
        options.out,
        options.participants,
    )?;
    // One thread: the clients only wait on their sockets (a person model
    // need not be Send), and the server is a process of its own.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("could not start the rehearsal's runtime")?;
    let bar = crate::progress::single(
        options.participants as u64,
        "{spinner} rehearsal: participants done {pos}/{len} [{elapsed}]",
        options.quiet,
    );
    let seed = options.seed;
    let local = tokio::task::LocalSet::new();
    let results: Vec<Result<ClientReport>> = local.block_on(&runtime, async {
        let clients: Vec<_> = who
            .iter()
            .zip(&tokens)
            .map(|(p, token)| {
                let (address, token, p) = (address.clone(), token.clone(), p.clone());
                let (study, worlds, bar) = (study.clone(), worlds.clone(), bar.clone());
                tokio::task::spawn_local(async move {
                    let report = client(address, token, p, study, worlds, seed).await;
                    bar.inc(1);
                    report
                })
            })
            .collect();
        let mut out = Vec::new();
        for c in clients {
            out.push(c.await.unwrap_or_else(|e| Err(anyhow::anyhow!("a client panicked: {e}"))));
        }
        out
    });
    bar.finish_and_clear();
    let _ = std::process::Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let _ = child.wait();
    let session_seconds = started.elapsed().as_secs_f64();
    let mut failed = Vec::new();
    for (p, r) in who.iter().zip(&results) {
        match r {
            Ok(r) if r.errors.is_empty() => {}
            Ok(r) => failed.push(format!("{}: the server said {:?}", p.id(), r.errors)),
            Err(e) => failed.push(format!("{e:#}")),
        }
    }
    if !failed.is_empty() {
        bail!("the rehearsal went wrong: {}", failed.join("; "));
    }
    println!(
        "rehearsal: {} participants ({}) through {} in {session_seconds:.0} s",
        options.participants,
        options.people.join(", "),
        options.study.display()
    );
    let report_options =
        mirl::study::report::ReportOptions { episodes: options.episodes, ..Default::default() };
    let report = super::report(options.out, None, &report_options, options.quiet)?;
    power(&report, &options.out.join("report"), options.seed)?;
    twin_errors(&who, options.out)?;
    println!("wrote:");
    written.print(options.out);
    Ok(())
}

/// The median delay a delay stands for.
fn median_delay(delay: mirl::people::person::Delay) -> f64 {
    match delay {
        mirl::people::person::Delay::Fixed { seconds } => seconds,
        mirl::people::person::Delay::Uniform { min, max } => (min + max) / 2.0,
        mirl::people::person::Delay::LogNormal { median, .. } => median,
    }
}

/// Each participant's twin against who they were: the errors of its
/// parameters, in `report/twins.md` (appended to `report.md`) and on stdout.
fn twin_errors(who: &[Participant], out: &Path) -> Result<()> {
    let fits = super::twins(out, None)?;
    let mut md = String::from(
        "\n## Teacher twins against who they were\n\nEach participant's twin (`mirl study twin`, \
         `report/twins/<id>.toml`) fitted from their log and stated weights, against the \
         simulated person they were (a uniform delay's median is its middle; a person \
         without a bias has 0).\n\n| participant | person | share judged (true) | flip (true) \
         | delay median s (true) | bias (true) | judges moves (true) |\n|---|---|---|---|---|---|---|\n",
    );
    let mut errors: [Vec<f64>; 4] = Default::default();
    for (id, fit) in &fits {
        let Some(p) = who.iter().find(|p| p.id() == *id) else {
            continue;
        };
        let faults = p.person.faults();
        let bias = if p.person.model_name() == "positive-bias" {
            p.person.params().get("bias").and_then(toml::Value::as_float).unwrap_or(0.5)
        } else {
            0.0
        };
        let truth = [
            faults.feedback_probability,
            faults.flip_probability,
            median_delay(faults.delay),
            bias,
        ];
        let got = [fit.feedback_probability, fit.flip_probability, fit.delay_median, fit.bias];
        let mut cells = Vec::new();
        for (i, (g, t)) in got.iter().zip(truth).enumerate() {
            if let Some(g) = g {
                errors[i].push((g - t).abs());
            }
            cells.push(format!("{} ({t:.2})", g.map_or_else(|| "—".into(), |g| format!("{g:.2}"))));
        }
        let moves = p.person.model_name() == "judges-moves";
        md += &format!(
            "| {id} | {} | {} | {} ({moves}) |\n",
            p.person.name(),
            cells.join(" | "),
            fit.judges_moves
        );
    }
    let mean = |e: &[f64]| {
        if e.is_empty() {
            "—".to_string()
        } else {
            format!("{:.3}", e.iter().sum::<f64>() / e.len() as f64)
        }
    };
    let summary = format!(
        "twins: mean absolute error of the share judged {}, the flip rate {}, the median delay {} s, \
         the bias {} (over {} participants)",
        mean(&errors[0]),
        mean(&errors[1]),
        mean(&errors[2]),
        mean(&errors[3]),
        fits.len()
    );
    println!("{summary}");
    md += &format!("\n{summary}.\n");
    write_beside_report(&out.join("report"), "twins.md", &md)
}

/// Writes `md` to `dir/name` and appends it to the report beside it
/// (`dir/report.md`).
fn write_beside_report(dir: &Path, name: &str, md: &str) -> Result<()> {
    let file = dir.join(name);
    std::fs::write(&file, md).with_context(|| format!("could not write {}", file.display()))?;
    let path = dir.join("report.md");
    let mut text = std::fs::read_to_string(&path).unwrap_or_default();
    text += md;
    mirl::robot::checkpoint::write_atomically(&path, text.as_bytes())
        .with_context(|| format!("could not write {}", path.display()))
}

/// Participants per condition at 80 % power, per pair of conditions, by
/// resampling the rehearsal's; written to `power.md` beside the report
/// and appended to `report.md`.
fn power(report: &mirl::study::report::StudyReport, out: &Path, seed: u64) -> Result<()> {
    use mirl::study::report::{participants_for, power_curve};
    const SIZES: [usize; 14] = [2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 30, 50, 80, 120];
    /// Fewer scored participants a condition than this, and the estimate says it is rough.
    const FEWEST: usize = 8;
    let mut md = String::from(
        "\n## Participants needed (from this rehearsal)\n\nPer pair of conditions: the share of \
         500 simulated studies of n participants per condition (drawn with replacement from \
         this study's participants, by their final % of oracle) whose permutation test (199 \
         relabellings) finds p ≤ 0.05; the fewest n at 80 % power.\n\n| a | b | measured \
         difference (points) | n per condition at 80 % power | power at n = 5, 10, 20, 50 |\n\
         |---|---|---:|---:|---|\n",
    );
    for (pair, c) in report.comparisons.iter().enumerate() {
        let finals = |name: &str| -> Vec<f64> {
            report
                .participants
                .iter()
                .filter(|p| p.condition.as_deref() == Some(name))
                .filter_map(mirl::study::report::ParticipantResult::end)
                .collect()
        };
        let seed = Stream::RehearsalPower { pair }.seed(seed);
        let (a, b) = (finals(&c.a), finals(&c.b));
        let curve = power_curve(&a, &b, &SIZES, 0.05, 500, 199, seed);
        // Resampling a handful says little of the spread of many.
        let few = if a.len().min(b.len()) < FEWEST {
            format!(" (from only {} and {} participants: a rough guide)", a.len(), b.len())
        } else {
            String::new()
        };
        let at = |n: usize| {
            curve
                .iter()
                .find(|(s, _)| *s == n)
                .map_or_else(|| "—".into(), |(_, p)| format!("{:.0} %", 100.0 * p))
        };
        let needed = participants_for(&curve, 0.8)
            .map_or_else(|| format!("more than {}", SIZES[SIZES.len() - 1]), |n| n.to_string());
        println!(
            "{} - {}: {:+.1} points; to detect it at 80 % power: {needed} participants per \
             condition{few}",
            c.a,
            c.b,
            100.0 * c.difference
        );
        md += &format!(
            "| {} | {} | {:.1} | {needed}{few} | {}, {}, {}, {} |\n",
            c.a,
            c.b,
            100.0 * c.difference,
            at(5),
            at(10),
            at(20),
            at(50)
        );
    }
    if report.comparisons.is_empty() {
        md += "\nNo two conditions both have scored participants: nothing to compare.\n";
    }
    write_beside_report(out, "power.md", &md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn participants_take_the_people_in_turn_and_like_something_on_the_scale() {
        let people = [person("attentive").unwrap(), person("graded").unwrap()];
        let scale = StatedPreferences::default();
        let who = participants(&people, &scale, 3, 40, 9).unwrap();
        assert_eq!(who.len(), 40);
        for p in &who {
            assert_eq!(p.person, people[p.index % 2]);
            assert!(p.weights.iter().all(|w| scale.weight_of(&label_of(&scale, *w)) == Some(*w)));
            assert!(p.weights.iter().any(|&w| w > 0.0), "{:?}", p.weights);
        }
        // Their own streams: not all alike, and the same again from the seed.
        assert!(who.iter().any(|p| p.weights != who[0].weights));
        let again = participants(&people, &scale, 3, 40, 9).unwrap();
        assert!(who.iter().zip(&again).all(|(a, b)| a.weights == b.weights));
        // A scale with nothing liked cannot make a participant.
        let gloomy = StatedPreferences {
            scale: vec![
                mirl::study::design::ScalePoint { label: "no".into(), weight: -1.0 },
                mirl::study::design::ScalePoint { label: "meh".into(), weight: 0.0 },
            ],
            ..Default::default()
        };
        assert!(
            participants(&people, &gloomy, 3, 2, 0)
                .unwrap_err()
                .to_string()
                .contains("no point above 0")
        );
        assert!(person("nobody").unwrap_err().to_string().contains("use one of ideal, attentive"));
    }
}
