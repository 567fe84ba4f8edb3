//! Distillation against hand-made worlds and small budgets (each under a
//! second).

use mirl_env::WeightRange;
use mirl_env::entities::EntityView;

use super::rounds::*;
use super::*;
use crate::robot::set_robot::{ActScratch, Rollout};

/// A 5x5 world and a small network and budget (under a second).
pub(crate) fn small() -> (WorldConfig, DistillConfig) {
    let world = WorldConfig {
        width: 5,
        height: 5,
        fruits_per_type: 2,
        max_steps: 20,
        ..WorldConfig::default()
    };
    let config = DistillConfig {
        rounds: 3,
        states_per_round: 3_000,
        epochs: 4,
        phi: vec![32, 32],
        rho: vec![64],
        psi: vec![32],
        eval_profiles: 4,
        eval_episodes: 4,
        ..DistillConfig::default()
    };
    (world, config)
}

#[test]
fn a_distilled_robot_acts_for_the_preference_it_is_told() {
    // A small world and budget: under a second.
    let (world, config) = small();
    let (robot, reports) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
    assert_eq!(reports.len(), 3);
    assert!(reports.windows(2).all(|r| r[1].states > r[0].states));
    assert!(reports.iter().all(|r| r.told_truth.is_some()), "each round is measured");
    assert!(reports[2].agreement > 0.6, "{reports:?}");
    let profiles = crate::people::profiles::held_out(WeightRange::default(), 3, 12, 5)
        .into_iter()
        .filter(|w| w.iter().any(|&v| v > 0.0))
        .collect::<Vec<_>>();
    let (trained, _) = told_truth(&robot, &world, &profiles, 10, 16, 2).unwrap();
    let untrained = SetRobot { net: SetNet::new(set_shape(&config), 99), ..robot.clone() };
    let (random, _) = told_truth(&untrained, &world, &profiles, 10, 16, 2).unwrap();
    // 9,000 states: near the planner already (the paper's world gets
    // 99 % in a minute), far above an untrained robot.
    assert!(
        trained > 60.0 && trained > random + 30.0,
        "distilled {trained} %, untrained {random} %"
    );
    // Same seed, same robot.
    let (again, _) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
    assert_eq!(again.net.params, robot.net.params);
    assert_eq!(robot.trained_on, TrainedOn::world(&world));
    // Acting with a rollout: act() is then act_rolling_out(), at least
    // as good here, and a file keeps no such choice.
    let rolling = SetRobot { rollout: Some(Rollout { top: 3, width: 1 }), ..robot.clone() };
    let (searched, _) = told_truth(&rolling, &world, &profiles, 10, 16, 2).unwrap();
    assert!(searched + 0.5 >= trained, "rollout {searched} % against {trained} % alone");
    let mut env =
        FruitWorld::new(&world, &Task::new("t", vec![1.0, -0.5, 0.3], vec![0.0; 3], 3).unwrap())
            .unwrap();
    let mut obs = vec![0.0; env.observation_len()];
    let (mut alone, mut scratch) = (0, ActScratch::default());
    for e in 0..20 {
        env.reset(Some(e), &mut obs).unwrap();
        let told = [1.0, -0.5, 0.3];
        let a = rolling.act(&env, &told, &mut scratch);
        assert_eq!(a, rolling.act_rolling_out(&env, &told, 3, 1, &mut scratch).unwrap());
        alone += usize::from(a != robot.act(&env, &told, &mut scratch));
    }
    assert!(alone > 0, "in 20 first states the rollout chose otherwise at least once");
    let path =
        std::env::temp_dir().join(format!("mirl-rollout-{}.safetensors", std::process::id()));
    rolling.save(&path).unwrap();
    assert_eq!(SetRobot::load(&path).unwrap().rollout, None);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_bad_distill_section_names_its_field() {
    let bad = |config: DistillConfig| config.validate().unwrap_err().to_string();
    let base = DistillConfig::default();
    assert!(bad(DistillConfig { phi: vec![64, 0], ..base.clone() }).contains("phi"));
    assert!(bad(DistillConfig { psi: vec![8; 9], ..base.clone() }).contains("at most 8 layers"));
    assert!(bad(DistillConfig { rounds: 0, ..base.clone() }).contains("rounds"));
    assert!(bad(DistillConfig { lr: f32::NAN, ..base.clone() }).contains("lr"));
    assert!(bad(DistillConfig { beta_decay: 1.5, ..base.clone() }).contains("beta_decay"));
    let text = "[distill]\nrounds = 2\nhead = \"actions\"\n";
    let config = crate::Config::from_toml(text, std::path::Path::new("t.toml")).unwrap();
    assert_eq!((config.distill.rounds, config.distill.head), (2, HeadKind::Actions));
    let typo = "[distill]\nround = 2\n";
    assert!(crate::Config::from_toml(typo, std::path::Path::new("t.toml")).is_err());
    base.validate().unwrap();
}

#[test]
fn a_curriculum_draws_valid_worlds_in_its_ranges_and_records_them() {
    let range = WorldRange {
        size: [5, 9],
        types: [2, 5],
        fruits_per_type: [1, 3],
        walls: [0, 3],
        steps_per_side: [3.0, 5.0],
    };
    range.validate().unwrap();
    let mut rng = Pcg64Mcg::seed_from_u64(3);
    let base = WorldConfig::default();
    let (mut sides, mut types, mut walled) = (Vec::new(), Vec::new(), 0);
    for _ in 0..300 {
        let world = range.draw(&base, &mut rng);
        world.validate().unwrap();
        assert!(range.trained_on().outside(&world).is_empty(), "{world:?}");
        sides.push(world.width);
        types.push(world.fruit_type_count());
        walled += usize::from(!world.walls.is_empty());
    }
    // Every end of each range is drawn.
    for (values, [low, high]) in [(sides, range.size), (types, range.types)] {
        assert!(values.contains(&low) && values.contains(&high));
    }
    assert!(walled > 100 && walled < 300, "{walled} of 300 with walls");
    // A world past a range is named with it.
    let big = WorldConfig { width: 16, height: 16, max_steps: 40, ..base };
    let outside = range.trained_on().outside(&big);
    assert_eq!(outside, ["width 16 (trained on 5 to 9)", "height 16 (trained on 5 to 9)"]);
    // Ranges a world cannot hold are refused.
    let crowded = WorldRange { size: [3, 4], types: [4, 5], ..range };
    assert!(crowded.validate().is_err());
    let backwards = WorldRange { types: [5, 2], ..range };
    assert!(backwards.validate().unwrap_err().to_string().contains("worlds.types"));
}

#[test]
fn a_robot_file_reads_back_the_same_robot_and_refuses_what_is_not_one() {
    let (world, config) = small();
    let config = DistillConfig { rounds: 1, states_per_round: 500, ..config };
    let (robot, _) = distill(&world, &config, 4, "[world]\n".into(), |_| {}).unwrap();
    let dir = std::env::temp_dir().join(format!("mirl-set-robot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("robot.safetensors");
    robot.save(&path).unwrap();
    let back = SetRobot::load(&path).unwrap();
    assert_eq!(back.net.params, robot.net.params);
    assert_eq!(back.net.shape(), robot.net.shape());
    assert_eq!((back.trained_on, back.view), (robot.trained_on, robot.view));
    assert_eq!((back.seed, back.experience), (4, 500));
    assert_eq!(back.config_toml, "[world]\n");
    // The same robot, the same bytes.
    assert_eq!(robot.to_bytes(&path).unwrap(), std::fs::read(&path).unwrap());
    assert_eq!(
        crate::robot::checkpoint::format_of(&path).unwrap(),
        crate::robot::set_robot::FORMAT_NAME
    );
    // A network robot's reader names what the file is.
    let err = crate::robot::checkpoint::read(&path).unwrap_err().to_string();
    assert!(err.contains("set robot") && err.contains("mirl eval"), "{err}");
    // A truncated file is refused, not read.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = SetRobot::load(&path).unwrap_err().to_string();
    assert!(err.contains("truncated or corrupted"), "{err}");
    // Sizes past what mirl makes are refused before they are allocated.
    let shape = SetShape { phi: vec![5000], ..robot.net.shape().clone() };
    let wide = SetRobot { net: SetNet::new(shape, 0), ..robot.clone() };
    wide.save(&path).unwrap();
    let err = SetRobot::load(&path).unwrap_err().to_string();
    assert!(err.contains("1 to 4096 a layer"), "{err}");
    // Another walls view than its network's is refused.
    let other = SetRobot { view: EntityView { wall_radius: 1, ..robot.view }, ..robot };
    other.save(&path).unwrap();
    let err = SetRobot::load(&path).unwrap_err().to_string();
    assert!(err.contains("the context's numbers"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_robot_reading_neighbours_learns_keeps_them_in_its_file_and_repeats() {
    let (world, config) = small();
    let config = DistillConfig { neighbours: true, ..config };
    let (robot, reports) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
    assert_eq!(robot.net.shape().entity, robot.view.fruit_features());
    assert!(robot.view.neighbours);
    assert!(reports[2].agreement > 0.6, "{reports:?}");
    let (again, _) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
    assert_eq!(again.net.params, robot.net.params);
    let dir = std::env::temp_dir().join(format!("mirl-set-neighbours-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("robot.safetensors");
    robot.save(&path).unwrap();
    let back = SetRobot::load(&path).unwrap();
    assert_eq!((back.view, back.net.params.clone()), (robot.view, robot.net.params.clone()));
    // A value that is neither true nor false is named as such.
    let bytes = std::fs::read(&path).unwrap();
    let at = bytes.windows(19).position(|w| w == b"\"neighbours\":\"true\"").unwrap();
    let mut bad = bytes.clone();
    bad[at + 14..at + 18].copy_from_slice(b"yes!");
    std::fs::write(&path, &bad).unwrap();
    let err = SetRobot::load(&path).unwrap_err().to_string();
    assert!(err.contains("neighbours") && err.contains("not true or false"), "{err}");
    // A file that says it reads plain fruits, of a network that reads
    // neighbours, is refused by name.
    let plain = SetRobot { view: EntityView { neighbours: false, ..robot.view }, ..robot };
    plain.save(&path).unwrap();
    let err = SetRobot::load(&path).unwrap_err().to_string();
    assert!(err.contains("the numbers per fruit"), "{err}");
    // A robot without neighbours writes no key for them: its file is
    // what builds before them wrote, and read.
    let config = DistillConfig { neighbours: false, rounds: 1, states_per_round: 200, ..config };
    let (plain, _) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
    plain.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert!(!bytes.windows(10).any(|w| w == b"neighbours"));
    assert!(!SetRobot::load(&path).unwrap().view.neighbours);
    std::fs::remove_dir_all(&dir).unwrap();
}
