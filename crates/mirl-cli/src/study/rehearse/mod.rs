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

mod client;
mod findings;

use client::{ClientReport, client};
use findings::{power, twin_errors};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use mirl::base::streams::Stream;
use mirl::people::person::PersonSpec;
use mirl_env::{Cell, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde_json::{Value, json};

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
    let (report, report_dir) = super::report(options.out, None, &report_options, options.quiet)?;
    power(&report, &report_dir, options.seed)?;
    twin_errors(&who, options.out)?;
    println!("wrote:");
    written.print(options.out);
    Ok(())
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
