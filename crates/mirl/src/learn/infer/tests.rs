//! The posterior against hand-computed cases and simulated people.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use super::likelihood::*;
use super::posterior::*;
use super::*;
use crate::people::credit::CreditWindow;

/// An ideal person with weights `w` signals about `n` picks of random
/// types (the binary teacher: approve with probability p_k(w)).
fn teach(w: &[f32], n: usize, seed: u64) -> Posterior {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let config = InferConfig { flip: 0.01, ..InferConfig::default() };
    let mut posterior = Posterior::new(config, w.len(), seed + 1).unwrap();
    for _ in 0..n {
        let kind = rng.random_range(0..w.len());
        let approve = rng.random_bool(approval_probability(w, kind));
        posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
    }
    posterior
}

#[test]
fn optimism_tells_each_type_its_upper_quantile() {
    let config = InferConfig { particles: 4096, ..InferConfig::default() };
    let belief = Posterior::new(config, 3, 4).unwrap();
    // The prior is uniform on [-1, 1]: its 0.95 quantile is 0.9, its median 0.
    let high = belief.upper_quantiles(0.95);
    assert!(high.iter().all(|&q| (q - 0.9).abs() < 0.03), "{high:?}");
    let mut rng = Pcg64Mcg::seed_from_u64(0);
    // No signal yet: the level is 1 - 1/2, the median.
    let told = belief.told(Exploration::Optimistic, &mut rng);
    assert!(told.iter().all(|&q| q.abs() < 0.05), "{told:?}");
    assert_eq!(Exploration::Optimistic.name(), "optimistic");
}

#[test]
fn a_learnt_bias_reads_a_lenient_persons_approvals_of_a_dislike_as_leniency() {
    // The positive-bias person (bias 0.5): a pick of a type whose
    // approval probability is p is approved with p + 0.5 (1 - p), and
    // a disapproval voiced half the time; so of the signals, a disliked
    // type (p = 0) draws 2/3 approvals, the favourite all.
    let w = [1.0f32, 0.4, -0.8];
    let signal_about = |kind: usize, rng: &mut Pcg64Mcg| -> Option<bool> {
        let p = approval_probability(&w, kind);
        if rng.random_bool(p + 0.5 * (1.0 - p)) {
            Some(true)
        } else {
            rng.random_bool(0.5).then_some(false)
        }
    };
    let read = |learn_bias: bool, seed: u64| {
        let config = InferConfig { learn_bias, ..InferConfig::default() };
        let mut posterior = Posterior::new(config, 3, seed).unwrap();
        let mut rng = Pcg64Mcg::seed_from_u64(seed + 100);
        while posterior.signals() < 200 {
            let kind = rng.random_range(0..3);
            if let Some(approve) = signal_about(kind, &mut rng) {
                posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
            }
        }
        posterior
    };
    for seed in 0..3 {
        let lenient = read(true, seed);
        let strict = read(false, seed);
        // Without a bias the dislike is read as liked (about 2/3 of the
        // favourite); with one it is read as disliked, and the bias is
        // learnt near what the signals show (approval floor 2/3).
        assert!(strict.liked()[2] > 0.8, "seed {seed}: {:?}", strict.liked());
        assert!(lenient.liked()[2] < 0.5, "seed {seed}: {:?}", lenient.liked());
        assert!((lenient.bias() - 2.0 / 3.0).abs() < 0.15, "seed {seed}: {}", lenient.bias());
        assert!(lenient.mean()[0] > lenient.mean()[2] + 0.5, "{:?}", lenient.mean());
        assert_eq!(strict.bias(), 0.0);
    }
    // An unbiased person is read as one: the bias stays small.
    let mut posterior =
        Posterior::new(InferConfig { learn_bias: true, ..InferConfig::default() }, 3, 9).unwrap();
    let mut rng = Pcg64Mcg::seed_from_u64(7);
    for _ in 0..200 {
        let kind = rng.random_range(0..3);
        let approve = rng.random_bool(approval_probability(&w, kind));
        posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
    }
    assert!(posterior.bias() < 0.1, "{}", posterior.bias());
    assert!(posterior.liked()[2] < 0.2, "{:?}", posterior.liked());
}

#[test]
fn a_move_goes_toward_a_type_by_its_nearest_fruit() {
    use mirl_env::Cell;
    // Robot (2, 2) -> (3, 2). Type 0: nearest (4, 2) (2 away; (0, 0)
    // is 4), now 1 away: +1. Type 1: only (0, 2), 2 away, now 3: -1.
    // Type 2: (3, 0) and (3, 4) tie at 3 (the first is nearest), both
    // now 2: +1. Type 3: none left: 0. Type 4: (2, 4), 2 away, now 3: -1.
    let fruits = [
        (Cell(0, 0), 0),
        (Cell(4, 2), 0),
        (Cell(0, 2), 1),
        (Cell(3, 0), 2),
        (Cell(3, 4), 2),
        (Cell(2, 4), 4),
    ];
    assert_eq!(toward_types(5, fruits, Cell(2, 2), Cell(3, 2)), vec![1, -1, 1, 0, -1]);
    // Sideways of a fruit straight ahead is further: (2, 2) -> (2, 1)
    // from (4, 2) is 3 against 2.
    assert_eq!(toward_types(1, [(Cell(4, 2), 0)], Cell(2, 2), Cell(2, 1)), vec![-1]);
}

#[test]
fn each_step_is_judged_once_moves_and_picks_alike() {
    // Two steps, a move and a pick, credited 0.25 and 0.75. The first
    // signal takes its shares; a second one is read as about what is
    // left: 0.25 x 0.75 of the move and 0.75 x 0.25 of the pick.
    let toward = [1i8, -1];
    let (mut move_left, mut pick_left) = (1.0, 1.0);
    let (picks, moves) = credit_steps(
        true,
        [
            (StepKind::Move(&toward), 0.25, &mut move_left),
            (StepKind::Pick(1), 0.75, &mut pick_left),
        ],
    );
    assert_eq!(picks, vec![CreditedPick { kind: 1, weight: 0.75 }]);
    assert_eq!(moves, vec![CreditedMove { toward: vec![1, -1], weight: 0.25 }]);
    assert!((move_left - 0.75).abs() < 1e-12 && (pick_left - 0.25).abs() < 1e-12);
    let (picks, moves) = credit_steps(
        true,
        [
            (StepKind::Move(&toward), 0.25, &mut move_left),
            (StepKind::Pick(1), 0.75, &mut pick_left),
        ],
    );
    assert!((picks[0].weight - 0.1875).abs() < 1e-12 && (moves[0].weight - 0.1875).abs() < 1e-12);
}

#[test]
fn a_person_who_judges_moves_is_learnt_from_their_moves() {
    // The person likes type 1 most and judges moves: toward the
    // nearest type-1 fruit approved, away disapproved. Only moves are
    // credited, each toward some types and away from others at random.
    let read = |learn_moves: bool| {
        let config = InferConfig { learn_moves, ..InferConfig::default() };
        let mut posterior = Posterior::new(config, 3, 4).unwrap();
        let mut rng = Pcg64Mcg::seed_from_u64(5);
        let mut evidence = 0;
        for _ in 0..60 {
            let toward: Vec<i8> =
                (0..3).map(|_| if rng.random_bool(0.5) { 1 } else { -1 }).collect();
            let approve = toward[1] > 0;
            let moves = [CreditedMove { toward, weight: 1.0 }];
            evidence += usize::from(posterior.observe_steps(approve, &[], &moves));
        }
        (posterior, evidence)
    };
    let (learnt, evidence) = read(true);
    assert_eq!(evidence, 60);
    assert!(learnt.judges_moves() > 0.95, "{}", learnt.judges_moves());
    let mean = learnt.mean();
    assert!(mean[1] > mean[0] && mean[1] > mean[2], "type 1 is the favourite: {mean:?}");
    // Moves no signal spoke of say the person judges picks only: ten
    // of them take the odds of every move-judging particle that likes
    // something down 2^10; those that like nothing (1 in 8 of the
    // prior) judge no move, so about 0.5/8 / (0.5/8 + 0.5) = 0.11 is
    // left.
    let config = InferConfig { learn_moves: true, ..InferConfig::default() };
    let mut quiet = Posterior::new(config, 3, 4).unwrap();
    assert!((quiet.judges_moves() - 0.5).abs() < 0.05);
    for _ in 0..10 {
        assert!(quiet.observe_silent_move(&[1, -1, 1]));
    }
    assert!((quiet.judges_moves() - 0.11).abs() < 0.02, "{}", quiet.judges_moves());
    assert!(!quiet.observe_silent_move(&[0, 0, 0]), "a move toward nothing says nothing");
    // Without learn_moves, moves are no evidence at all.
    let (blind, evidence) = read(false);
    assert_eq!((evidence, blind.signals()), (0, 0));
    let mut blind = blind;
    assert!(!blind.observe_silent_move(&[1, -1, 1]));
    assert_eq!(blind.judges_moves(), 0.0);
}

#[test]
fn approval_follows_the_binary_teacher() {
    assert_eq!(approval_probability(&[0.6, 0.3, 0.1], 0), 1.0);
    assert!((approval_probability(&[0.6, 0.3, 0.1], 1) - 0.5).abs() < 1e-6);
    assert_eq!(approval_probability(&[0.6, 0.3, -0.5], 2), 0.0);
    assert_eq!(approval_probability(&[-0.6, -0.3], 0), 0.0);
}

#[test]
fn the_posterior_concentrates_on_what_an_ideal_person_likes() {
    // A seeded property test over random w: after 300 signals the
    // posterior knows which types are liked and how much, relative to
    // the best (what binary approvals identify).
    let mut rng = Pcg64Mcg::seed_from_u64(42);
    for case in 0..20u64 {
        let w: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let truth: Vec<f64> = (0..3).map(|k| approval_probability(&w, k)).collect();
        let posterior = teach(&w, 300, case);
        let approval = posterior.approval();
        let liked = posterior.liked();
        for k in 0..3 {
            assert!(
                (approval[k] - truth[k]).abs() < 0.12,
                "w {w:?}: p_{k} {} against {}",
                approval[k],
                truth[k]
            );
            // A clear like or dislike is known as such.
            if truth[k] > 0.25 {
                assert!(liked[k] > 0.9, "w {w:?}: type {k} liked with {}", liked[k]);
            }
            if w[k] < 0.0 && truth.iter().any(|&t| t > 0.0) {
                assert!(liked[k] < 0.2, "w {w:?}: type {k} liked with {}", liked[k]);
            }
        }
    }
}

#[test]
fn inference_holds_when_the_delay_is_the_credit_window_s() {
    // Steps shown every 0.25 s, a pick every 4 to 12 steps; the person
    // answers each pick 0.2-4 s later (the whole window), so a signal's
    // window often holds two or three picks. Credited through the
    // window, the posterior still finds the ordering of the likes.
    let w = [0.9f32, 0.2, -0.6];
    let window = CreditWindow::default();
    let mut rng = Pcg64Mcg::seed_from_u64(3);
    let mut posterior = Posterior::new(InferConfig::default(), 3, 4).unwrap();
    let mut picks: Vec<(u64, usize)> = Vec::new();
    let mut pending: Vec<(f64, bool)> = Vec::new();
    let mut step = 0u64;
    for _ in 0..600 {
        step += rng.random_range(4..13);
        let kind = rng.random_range(0..3);
        picks.push((step, kind));
        let approve = rng.random_bool(approval_probability(&w, kind) * 0.95 + 0.025);
        pending.push((step as f64 * 0.25 + rng.random_range(0.2..4.0), approve));
    }
    pending.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (time, approve) in pending {
        let credited: Vec<CreditedPick> = window
            .credit_uniform(time, 0.25, step + 1)
            .into_iter()
            .filter_map(|c| {
                picks
                    .iter()
                    .find(|(s, _)| *s == c.step)
                    .map(|&(_, kind)| CreditedPick { kind, weight: c.weight })
            })
            .collect();
        posterior.observe(approve, &credited);
    }
    let approval = posterior.approval();
    let liked = posterior.liked();
    assert!(approval[0] > approval[1] && approval[1] > approval[2], "{approval:?}");
    assert!(liked[0] > 0.9 && liked[2] < 0.3, "{liked:?}");
    assert!(posterior.signals() > 500);
}

/// An ideal person who likes `before` for `n` signals, then `after`;
/// returns the signals after the change until the posterior knows the
/// new likes (blueberry liked, strawberry not, both at 0.9), if it does
/// within `n`.
fn teach_a_change(config: InferConfig, n: usize, seed: u64) -> Option<usize> {
    let (before, after) = ([0.9f32, 0.2, -0.6], [-0.6f32, 0.2, 0.9]);
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut posterior = Posterior::new(config, 3, seed + 1).unwrap();
    for i in 0..2 * n {
        let w = if i < n { &before } else { &after };
        let kind = rng.random_range(0..3);
        let approve = rng.random_bool(approval_probability(w, kind));
        posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
        let liked = posterior.liked();
        if i >= n && liked[2] > 0.9 && liked[0] < 0.1 {
            return Some(i + 1 - n);
        }
    }
    None
}

#[test]
fn forgetting_follows_a_person_who_changes_their_mind() {
    // 200 signals liking strawberries and disliking blueberries, then
    // up to 200 the other way round: how many until it knows? `forget`
    // alone, without `refresh` (issue 23: it used to touch only the
    // evidence since the last resampling, and recovered 3 of 8).
    let tracking = InferConfig { forget: 0.05, refresh: 0.0, flip: 0.01, ..InferConfig::default() };
    let fixed = InferConfig { forget: 0.0, refresh: 0.0, flip: 0.01, ..InferConfig::default() };
    for seed in 0..8 {
        let quick = teach_a_change(tracking, 200, seed);
        assert!(quick.is_some_and(|n| n <= 40), "seed {seed}, forgetting: {quick:?}");
        let slow = teach_a_change(fixed, 200, seed);
        assert!(slow.is_none_or(|n| n > 100), "seed {seed}, fixed: {slow:?}");
    }
    // The defaults (`refresh`: a change weighed at each resampling)
    // recover too.
    for seed in 0..8 {
        let default = InferConfig { flip: 0.01, ..InferConfig::default() };
        let n = teach_a_change(default, 200, seed);
        assert!(n.is_some_and(|n| n <= 60), "seed {seed}, defaults: {n:?}");
    }
    let bad = InferConfig { forget: 1.5, ..InferConfig::default() };
    assert_eq!(Posterior::new(bad, 3, 0).unwrap_err().field, "forget");
}

#[test]
fn refresh_starts_particles_afresh_for_a_changed_mind_not_a_fixed_one() {
    // 200 signals of one person, then 200 more of the same person, or
    // of one who changed their mind. Over the last 200 the fixed mind's
    // evidence is explained by the cloud: its beliefs hold at every
    // signal, and few particles start afresh; the changed one's cloud
    // is replaced many times over.
    let config = InferConfig { flip: 0.01, ..InferConfig::default() };
    assert_eq!(config.refresh, 0.05);
    let (w, other) = ([0.9f32, 0.2, -0.6], [-0.6f32, 0.2, 0.9]);
    for seed in 0..6 {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut fixed = Posterior::new(config, 3, seed + 1).unwrap();
        let mut changed = Posterior::new(config, 3, seed + 2).unwrap();
        let mut before = (0, 0);
        for i in 0..400 {
            let kind = rng.random_range(0..3);
            let picks = [CreditedPick { kind, weight: 1.0 }];
            if i == 200 {
                before = (fixed.refreshed(), changed.refreshed());
            }
            fixed.observe(rng.random_bool(approval_probability(&w, kind)), &picks);
            let wants = if i < 200 { &w } else { &other };
            changed.observe(rng.random_bool(approval_probability(wants, kind)), &picks);
            let liked = fixed.liked();
            assert!(
                i < 200 || (liked[0] > 0.9 && liked[2] < 0.1),
                "seed {seed}, signal {i}: the fixed mind's posterior moved: {liked:?}"
            );
        }
        let fixed_after = fixed.refreshed() - before.0;
        let changed_after = changed.refreshed() - before.1;
        assert!(
            changed_after > 4 * fixed_after.max(1) && changed_after > 2048,
            "seed {seed}: {fixed_after} refreshed for the fixed mind, {changed_after} for the changed"
        );
    }
}

#[test]
fn credit_once_gives_a_pick_an_earlier_signal_spoke_for_no_more_weight() {
    // Two picks in a window: a blueberry a second ago, which a signal
    // of its own was about (its only pick), and a strawberry just now.
    let (mut blueberry, mut strawberry) = (1.0, 1.0);
    let first = credit_picks(true, [(2, 0.1, &mut blueberry)]);
    assert_eq!(first, [CreditedPick { kind: 2, weight: 0.1 }]);
    assert_eq!(blueberry, 0.0);
    let second = credit_picks(true, [(2, 0.25, &mut blueberry), (0, 0.1, &mut strawberry)]);
    assert_eq!(second, [CreditedPick { kind: 0, weight: 0.1 }]);
    assert_eq!(strawberry, 0.0);
    // Without it the blueberry takes most of the second signal.
    let (mut b, mut s) = (0.0, 1.0);
    let plain = credit_picks(false, [(2, 0.25, &mut b), (0, 0.1, &mut s)]);
    assert_eq!(plain.len(), 2);
    assert_eq!(plain[0], CreditedPick { kind: 2, weight: 0.25 });
    // Two fresh picks share a signal by their credit, and keep the rest.
    let (mut a, mut c) = (1.0, 1.0);
    let shared = credit_picks(true, [(0, 0.3, &mut a), (1, 0.1, &mut c)]);
    assert_eq!(shared.len(), 2);
    assert!((a - 0.25).abs() < 1e-12 && (c - 0.75).abs() < 1e-12, "{a} {c}");
}

/// An ideal person (every pick judged, never wrong, 0.3 s late) watching
/// a robot that picks every 1 to 8 steps of 0.25 s, mostly liked fruit
/// and a disliked one now and then; returns the posterior's P(liked) of
/// the disliked type after each signal past the first 40.
fn ideal_watching(w: [f32; 3], once: bool, seed: u64, signals: usize) -> Vec<f64> {
    let window = CreditWindow::default();
    let config = InferConfig { credit_once: once, ..InferConfig::default() };
    let mut posterior = Posterior::new(config, 3, derive(seed, 1)).unwrap();
    let mut rng = Pcg64Mcg::seed_from_u64(derive(seed, 2));
    let step = 0.25;
    let (mut now, mut shown) = (0u64, 0u64);
    let mut picks: Vec<(u64, usize, f64)> = Vec::new();
    let mut liked = Vec::new();
    while liked.len() < signals {
        now += rng.random_range(1..9);
        let kind = [0, 0, 0, 1, 1, 1, 2][rng.random_range(0..7)];
        picks.push((now, kind, 1.0));
        shown = shown.max(now + 1);
        // The signal about this pick, 0.3 s after it appeared.
        let time = now as f64 * step + 0.3;
        let approve = rng.random_bool(approval_probability(&w, kind));
        let credits = window.credit_uniform(time, step, shown);
        let in_window = picks.iter_mut().filter_map(|(at, kind, left)| {
            let c = credits.iter().find(|c| c.step == *at)?;
            Some((*kind, c.weight, left))
        });
        let credited = credit_picks(once, in_window);
        posterior.observe(approve, &credited);
        picks.retain(|&(at, _, _)| (at as f64 + 1.0) * step + window.max_delay > time);
        if posterior.signals() > 40 {
            liked.push(posterior.liked()[2]);
        }
    }
    liked
}

fn derive(seed: u64, part: u64) -> u64 {
    mirl_env::derive_seed(seed, part)
}

#[test]
fn an_ideal_person_never_teaches_that_a_disliked_type_is_liked() {
    // Issue 23: profile (1, 0.9, -1), the ideal person; the posterior
    // came to believe blueberries liked (0.91-0.96) after ~250 signals,
    // as approvals of the strawberries and apples picked after a
    // blueberry were read as partly about it. Scanned over seeds, with
    // each pick judged once it never leans to "liked".
    let w = [1.0f32, 0.9, -1.0];
    let mut worst = 0.0f64;
    for seed in 0..12 {
        let liked = ideal_watching(w, true, seed, 300);
        worst = liked.iter().copied().fold(worst, f64::max);
    }
    assert!(worst < 0.5, "P(blueberry liked) reached {worst}");
    // Reading every pick in a window by its credit alone drifts.
    let drifted = (0..12)
        .map(|seed| ideal_watching(w, false, seed, 300).into_iter().fold(0.0, f64::max))
        .fold(0.0f64, f64::max);
    assert!(drifted > 0.5, "without credit_once the worst was {drifted}");
}

#[test]
fn silence_is_evidence_only_when_it_depends_on_the_judgement() {
    // A person who says nothing about a pick they like half the time
    // and nearly always speaks up about one they do not.
    let w = [0.9f32, -0.6, 0.4];
    let silence = Silence { after_approval: 0.5, after_disapproval: 0.05 };
    let config = InferConfig { silence: Some(silence), ..InferConfig::default() };
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let mut p = Posterior::new(config, 3, 2).unwrap();
    for _ in 0..300 {
        let kind = rng.random_range(0..3);
        let approve = rng.random_bool(approval_probability(&w, kind));
        let silent = rng.random_bool(if approve { 0.5 } else { 0.05 });
        if silent {
            assert!(p.observe_silence(kind));
        } else {
            p.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
        }
    }
    let liked = p.liked();
    assert!(liked[0] > 0.9 && liked[1] < 0.2, "{liked:?}");
    assert!(p.silences() > 50);
    // Equal rates: silence moves nothing.
    let flat = Silence { after_approval: 0.3, after_disapproval: 0.3 };
    let config = InferConfig { silence: Some(flat), ..InferConfig::default() };
    let mut p = Posterior::new(config, 3, 2).unwrap();
    let before = p.liked();
    for _ in 0..50 {
        p.observe_silence(0);
    }
    let after = p.liked();
    assert!(before.iter().zip(&after).all(|(a, b)| (a - b).abs() < 1e-9), "{after:?}");
    // Without a model, silence is no evidence; a bad model is refused.
    assert!(!Posterior::new(InferConfig::default(), 3, 0).unwrap().observe_silence(0));
    let bad = Silence { after_approval: 1.0, after_disapproval: 0.3 };
    let bad = InferConfig { silence: Some(bad), ..InferConfig::default() };
    assert_eq!(bad.validate().unwrap_err().field, "silence.after_approval");
}

#[test]
fn a_learnt_flip_rate_finds_an_inconsistent_person() {
    // A person right 55 % of the time (flip 0.45) about random picks.
    let w = [0.9f32, -0.6, 0.4];
    let teach = |config: InferConfig, seed: u64| {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut posterior = Posterior::new(config, 3, seed + 1).unwrap();
        for _ in 0..600 {
            let kind = rng.random_range(0..3);
            let approve = rng.random_bool(approval_probability(&w, kind)) != rng.random_bool(0.45);
            posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
        }
        posterior
    };
    // A person whose mind is fixed, and a posterior told so (`refresh`
    // would read a person this noisy as one who keeps changing it).
    let learnt = InferConfig { learn_flip: true, refresh: 0.0, ..InferConfig::default() };
    let assumed = InferConfig { refresh: 0.0, ..InferConfig::default() };
    for seed in 0..4 {
        let p = teach(learnt, seed);
        // It learns that the person is mostly noise...
        assert!(p.flip() > 0.35, "seed {seed}: flip {}", p.flip());
        // ...and still, from 600 signals, which type is liked most.
        let liked = p.liked();
        assert!(liked[0] > 0.7 && liked[0] > liked[1], "seed {seed}: {liked:?}");
    }
    // Assumed 5 %, the posterior's flip is 0.05 whatever the person does.
    assert!((teach(assumed, 0).flip() - 0.05).abs() < 1e-9);
}

#[test]
fn it_scales_to_eight_types_and_refuses_bad_settings() {
    let w = [0.9f32, -0.5, 0.4, 0.1, -0.9, 0.7, -0.2, 0.3];
    let posterior = teach(&w, 400, 9);
    let liked = posterior.liked();
    assert!(liked[0] > 0.8 && liked[5] > 0.8, "{liked:?}");
    assert!(liked[1] < 0.3 && liked[4] < 0.3, "{liked:?}");
    assert!(posterior.resamples() > 0);
    let bad = InferConfig { flip: 0.5, ..InferConfig::default() };
    assert_eq!(Posterior::new(bad, 3, 0).unwrap_err().field, "flip");
    // A signal with no pick in its window is no evidence.
    let mut p = Posterior::new(InferConfig::default(), 3, 0).unwrap();
    assert!(!p.observe(true, &[]));
    assert_eq!(p.signals(), 0);
}
