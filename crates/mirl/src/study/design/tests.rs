//! A study's file checked field by field, conditions assigned in
//! balanced order, answers checked.

use super::*;

#[test]
fn conditions_go_round_in_balanced_order_and_a_dropout_gives_back_its_place() {
    let mut counts = vec![0; 3];
    let order: Vec<usize> = (0..7)
        .map(|_| {
            let c = balanced(&counts);
            counts[c] += 1;
            c
        })
        .collect();
    assert_eq!(order, [0, 1, 2, 0, 1, 2, 0]);
    // Six participants, two per condition. One of condition 1 finished
    // and left (their place holds), one of condition 0 is teaching,
    // one of condition 0 consented and has been away 20 minutes
    // (dropped out): the next participant gets condition 0.
    use std::time::Duration;
    let minutes = |m: u64| Some(Duration::from_secs(60 * m));
    let h = |condition, stage, away| Holder { condition, stage, away };
    let holders = [
        h(0, Stage::Session, None),
        h(0, Stage::Instructions, minutes(20)),
        h(1, Stage::Done, minutes(60)),
        h(1, Stage::Session, minutes(2)),
        h(2, Stage::Questionnaire, None),
        h(2, Stage::Session, None),
    ];
    let counts = holding(&holders, 3, Duration::from_secs(15 * 60));
    assert_eq!(counts, [1, 2, 2]);
    assert_eq!(balanced(&counts), 0);
    // Both of condition 0's first participants stayed away half an
    // hour, condition 1's finished: counted by consents (before issue
    // 23) it was [2, 1] and the next went to condition 1; they hold
    // none, so the next goes to condition 0.
    let gone = [
        h(0, Stage::Session, minutes(30)),
        h(0, Stage::Instructions, minutes(30)),
        h(1, Stage::Done, None),
    ];
    assert_eq!(balanced(&[2, 1]), 1);
    assert_eq!(holding(&gone, 2, Duration::from_secs(15 * 60)), [0, 1]);
    assert_eq!(balanced(&holding(&gone, 2, Duration::from_secs(15 * 60))), 0);
}

fn study(questions: Vec<Question>) -> Study {
    Study {
        title: "t".into(),
        consent: "c".into(),
        instructions: "i".into(),
        minutes: 1.0,
        conditions: Vec::new(),
        drop_after_minutes: 15.0,
        questions,
        stop_at_estimate: None,
        stated: None,
    }
}

#[test]
fn answers_are_checked_against_the_questions() {
    let s = study(vec![
        Question { id: "fun".into(), text: "Fun?".into(), kind: QuestionKind::Scale },
        Question { id: "why".into(), text: "Why?".into(), kind: QuestionKind::Text },
    ]);
    let answers = |pairs: &[(&str, &str)]| {
        pairs.iter().map(|(k, v)| ((*k).to_string(), (*v).to_string())).collect()
    };
    assert!(s.check_answers(&answers(&[("fun", "4"), ("why", "nice")])).is_ok());
    assert!(
        s.check_answers(&answers(&[("fun", "6"), ("why", "")]))
            .unwrap_err()
            .to_string()
            .contains("1 to 5")
    );
    assert!(s.check_answers(&answers(&[("fun", "3")])).unwrap_err().to_string().contains("Why?"));
    // The largest answers fit the server's limit, in any script.
    for worst in ["\u{1f}", "é", "\u{1f600}", "\"", "x"] {
        let text = worst.repeat(MAX_ANSWER_CHARS);
        let message = serde_json::json!({"type": "answers", "answers": {"fun": "5", "why": text}});
        assert!(message.to_string().len() <= s.max_answers_bytes(&[]), "{worst:?}");
    }
    let long = "x".repeat(MAX_ANSWER_CHARS + 1);
    assert!(s.check_answers(&answers(&[("fun", "3"), ("why", &long)])).is_err());
    let extra = answers(&[("fun", "3"), ("why", ""), ("../x", "1")]);
    assert!(s.check_answers(&extra).unwrap_err().to_string().contains("no question"));
}

#[test]
fn the_example_study_reads() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/studies/example.toml");
    let file: StudyFile = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut study = file.study;
    assert_eq!(study.conditions.len(), 2);
    assert_eq!(study.questions.len(), 3);
    assert_eq!(study.stated, Some(StatedPreferences::default()), "the defaults, spelt out");
    // Its models are made by `mirl pretrain`; any file stands in here.
    for c in &mut study.conditions {
        c.model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    }
    study.check().unwrap();
}

#[test]
fn a_conditions_speed_is_steps_a_second_and_the_older_pace_still_reads() {
    let condition = |extra: &str| -> Condition {
        toml::from_str(&format!("name = \"c\"\nmodel = \"m\"\n{extra}")).unwrap()
    };
    assert_eq!(condition("speed = 4.0").speed(), 4.0);
    assert_eq!(condition("pace = 0.5").speed(), 2.0, "seconds a step, as before");
    assert_eq!(condition("").speed(), DEFAULT_SPEED);
    let mut s = study(Vec::new());
    s.conditions.push(Condition {
        model: PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"),
        ..condition("speed = 2.0\npace = 0.5")
    });
    assert!(s.check().unwrap_err().to_string().contains("both speed and pace"));
    s.conditions[0].pace = None;
    s.conditions[0].speed = Some(50.0);
    assert!(s.check().unwrap_err().to_string().contains("between 0.2 and 10 steps a second"));
}

#[test]
fn a_study_without_conditions_or_with_bad_ids_is_refused() {
    let s = study(Vec::new());
    assert!(s.check().unwrap_err().to_string().contains("conditions is empty"));
    let mut s =
        study(vec![Question { id: "a b".into(), text: "?".into(), kind: QuestionKind::Text }]);
    s.conditions.push(Condition {
        name: "c".into(),
        model: PathBuf::from("Cargo.toml"),
        learner: None,
        speed: Some(2.0),
        pace: None,
        credit: None,
    });
    assert!(s.check().unwrap_err().to_string().contains("questions[0].id"));
}

#[test]
fn a_stop_level_outside_0_to_1_is_refused_by_name() {
    for bad in [0.0, 1.5, f64::NAN] {
        let s = Study { stop_at_estimate: Some(bad), ..study(Vec::new()) };
        let e = s.check().unwrap_err().to_string();
        assert!(e.contains("study.stop_at_estimate must be a share of the best"), "{e}");
    }
    let s = Study { stop_at_estimate: Some(0.9), ..study(Vec::new()) };
    assert!(s.check().unwrap_err().to_string().contains("conditions is empty"));
}

#[test]
fn a_stated_scale_is_checked_by_name_and_maps_labels_to_weights() {
    let stated: StatedPreferences = toml::from_str("").unwrap();
    assert_eq!(stated, StatedPreferences::default());
    stated.check().unwrap();
    assert_eq!(stated.weight_of("like a little"), Some(0.5));
    assert_eq!(stated.weight_of("love"), None);
    let point = |label: &str, weight: f32| ScalePoint { label: label.into(), weight };
    for (scale, says) in [
        (vec![point("yes", 1.0)], "has 1 points"),
        (vec![point("no", -1.0), point("no", 1.0)], "scale[1].label must be unique"),
        (vec![point("", -1.0), point("yes", 1.0)], "scale[0].label"),
        (vec![point("no", -1.5), point("yes", 1.0)], "scale[0].weight must be a weight in [-1, 1]"),
        (vec![point("no", f32::NAN), point("yes", 1.0)], "scale[0].weight"),
        (vec![point("no", -1.0), point(&"x".repeat(61), 1.0)], "scale[1].label"),
    ] {
        let e = StatedPreferences { scale, ..StatedPreferences::default() }.check().unwrap_err();
        assert!(e.to_string().contains(says), "{e}");
    }
    // A study file's section reads, and a bad one is refused at load.
    let mut s = study(Vec::new());
    s.stated = Some(StatedPreferences { scale: vec![point("x", 2.0)], ..Default::default() });
    assert!(s.check().unwrap_err().to_string().contains("study.stated.scale has 1 points"));
}

#[test]
fn stated_preferences_are_checked_against_the_conditions_fruit() {
    let types: Vec<String> = ["strawberry", "apple"].map(String::from).to_vec();
    let given = |pairs: &[(&str, &str)]| -> std::collections::BTreeMap<String, String> {
        pairs.iter().map(|(k, v)| ((*k).to_string(), (*v).to_string())).collect()
    };
    let mut s = study(Vec::new());
    assert_eq!(s.check_stated(&types, None), Ok(None));
    let both = given(&[("strawberry", "like a lot"), ("apple", "dislike a little")]);
    assert_eq!(s.check_stated(&types, Some(&both)), Err(AnswerProblem::NotAsked));
    s.stated = Some(StatedPreferences::default());
    assert_eq!(s.check_stated(&types, Some(&both)), Ok(Some(vec![1.0, -0.5])));
    assert_eq!(s.check_stated(&types, None), Err(AnswerProblem::StatedMissing));
    let one = given(&[("apple", "like a lot")]);
    assert_eq!(
        s.check_stated(&types, Some(&one)),
        Err(AnswerProblem::Unrated("strawberry".into()))
    );
    let off = given(&[("strawberry", "love"), ("apple", "like a lot")]);
    assert!(matches!(
        s.check_stated(&types, Some(&off)),
        Err(AnswerProblem::OffTheStatedScale { .. })
    ));
    let extra =
        given(&[("strawberry", "like a lot"), ("apple", "like a lot"), ("../x", "like a lot")]);
    assert_eq!(
        s.check_stated(&types, Some(&extra)),
        Err(AnswerProblem::NoSuchFruit("../x".into()))
    );
    // The largest answers with stated preferences fit the server's
    // limit: every type rated with the longest label, the worst script.
    let long = StatedPreferences {
        scale: vec![
            ScalePoint { label: "\u{1f}".repeat(MAX_LABEL_CHARS), weight: -1.0 },
            ScalePoint { label: "y".into(), weight: 1.0 },
        ],
        ..Default::default()
    };
    s.stated = Some(long.clone());
    let types: Vec<String> = vec!["\u{1f}".repeat(30), "é".repeat(12)];
    let stated: serde_json::Map<String, serde_json::Value> =
        types.iter().map(|t| (t.clone(), long.scale[0].label.clone().into())).collect();
    let message = serde_json::json!({"type": "answers", "answers": {}, "stated": stated});
    let limit = s.max_answers_bytes(&[vec!["a".into()], types]);
    assert!(message.to_string().len() <= limit, "{} > {limit}", message.to_string().len());
}
