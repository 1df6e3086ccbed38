//! The resume policy on run directories of hand-made checkpoints (no GPU: the policy reads only
//! the files' headers, configurations and iterations).

use super::*;
use crate::checkpoint::{write_rotating, Checkpoint};

fn scratch(name: &str) -> RunDir {
    let dir = std::env::temp_dir().join(format!("texavatars-resume-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    RunDir::new(dir)
}

fn checkpoint_of(config: &TrainConfig, iteration: u64) -> Checkpoint {
    let config: serde_json::Value = serde_json::from_str(&config.to_json()).unwrap();
    Checkpoint { iteration, meta: serde_json::json!({ "config": config }), arrays: Vec::new() }
}

/// Two generations: iteration 2 in `.prev`, 4 in the newest.
fn two_generations(dir: &RunDir, config: &TrainConfig) {
    write_rotating(&dir.checkpoint(), &checkpoint_of(config, 2)).unwrap();
    write_rotating(&dir.checkpoint(), &checkpoint_of(config, 4)).unwrap();
}

fn flip_byte(path: &std::path::Path, at: usize) {
    let mut bytes = std::fs::read(path).unwrap();
    bytes[at] ^= 0xff;
    std::fs::write(path, bytes).unwrap();
}

fn resumed(start: Start) -> Resume {
    match start {
        Start::Resume(r) => *r,
        other => panic!("expected a resume, got {other:?}"),
    }
}

#[test]
fn an_empty_directory_starts_fresh_or_is_refused_when_a_resume_is_required() {
    let dir = scratch("fresh");
    let small = TrainConfig::small();
    match decide(&dir, &ResumePolicy::IDEMPOTENT, Some(&small), Some(7)).unwrap() {
        Start::Fresh(c) => assert_eq!(*c, TrainConfig { iterations: 7, ..small.clone() }),
        other => panic!("expected a fresh start, got {other:?}"),
    }
    let e = decide(&dir, &ResumePolicy::REQUIRE, None, None).unwrap_err();
    assert!(matches!(e, ResumeError::NoCheckpoint { .. }), "{e}");
    assert!(e.to_string().contains("no checkpoint in run directory"), "{e}");
}

#[test]
fn a_restart_ignores_the_checkpoint() {
    let dir = scratch("restart");
    let small = TrainConfig::small();
    two_generations(&dir, &small);
    let seed5 = TrainConfig { seed: 5, ..small };
    assert!(
        matches!(decide(&dir, &ResumePolicy::RESTART, Some(&seed5), None).unwrap(), Start::Fresh(c) if *c == seed5)
    );
}

#[test]
fn a_resume_continues_the_newest_with_the_asked_length() {
    let dir = scratch("resume");
    let small = TrainConfig::small();
    two_generations(&dir, &small);
    let r = resumed(decide(&dir, &ResumePolicy::REQUIRE, None, Some(9)).unwrap());
    assert_eq!((r.checkpoint.iteration, &r.path, r.fell_back.is_none()), (4, &dir.checkpoint(), true));
    assert_eq!(r.config, TrainConfig { iterations: 9, ..small.clone() });
    // The same configuration asked for again (another length) resumes too.
    let longer = TrainConfig { iterations: 12, ..small };
    let r = resumed(decide(&dir, &ResumePolicy::IDEMPOTENT, Some(&longer), None).unwrap());
    assert_eq!(r.config, longer);
}

#[test]
fn a_changed_configuration_is_refused_naming_every_field_unless_the_checkpoints_is_taken() {
    let dir = scratch("changed");
    let small = TrainConfig::small();
    two_generations(&dir, &small);
    let asked = TrainConfig { seed: small.seed + 2, emotion_code: !small.emotion_code, ..small.clone() };
    let e = decide(&dir, &ResumePolicy::IDEMPOTENT, Some(&asked), None).unwrap_err();
    let ResumeError::ChangedConfig { differences, .. } = &e else { panic!("{e}") };
    let fields: Vec<&str> = differences.iter().map(|d| d.field.as_str()).collect();
    assert_eq!(fields, ["emotion_code", "seed"]);
    assert!(e.to_string().contains("another configuration") && e.to_string().contains("seed"), "{e}");
    let take = ResumePolicy { on_changed_config: OnChangedConfig::UseCheckpoint, ..ResumePolicy::IDEMPOTENT };
    let r = resumed(decide(&dir, &take, Some(&asked), Some(6)).unwrap());
    assert_eq!(r.config, TrainConfig { iterations: 6, ..small });
}

#[test]
fn a_corrupt_newest_checkpoint_falls_back_to_the_previous_one() {
    let dir = scratch("corrupt");
    let small = TrainConfig::small();
    two_generations(&dir, &small);
    flip_byte(&dir.checkpoint(), 40);
    let r = resumed(decide(&dir, &ResumePolicy::REQUIRE, None, None).unwrap());
    assert_eq!((r.checkpoint.iteration, &r.path), (2, &dir.previous_checkpoint()));
    let why = r.fell_back.clone().expect("the reason the newest was passed over");
    assert!(why.contains(&dir.checkpoint().display().to_string()) && why.contains("previous checkpoint"), "{why}");
    // The refused newest is set aside, the good previous one stays.
    let moved = set_aside_refused(&dir, &r).unwrap();
    assert_eq!(moved, Some((dir.checkpoint(), dir.refused_checkpoint())));
    assert!(!dir.checkpoint().exists() && dir.previous_checkpoint().is_file() && dir.refused_checkpoint().is_file());
    // With only the previous generation left, a resume still finds it.
    let r = resumed(decide(&dir, &ResumePolicy::IDEMPOTENT, Some(&small), None).unwrap());
    assert_eq!(r.path, dir.previous_checkpoint());
}

#[test]
fn both_generations_corrupt_is_an_error_naming_both_files() {
    let dir = scratch("both");
    two_generations(&dir, &TrainConfig::small());
    flip_byte(&dir.checkpoint(), 40);
    let prev = dir.previous_checkpoint();
    std::fs::write(&prev, &std::fs::read(&prev).unwrap()[..30]).unwrap();
    let e = decide(&dir, &ResumePolicy::REQUIRE, None, None).unwrap_err();
    assert!(matches!(e, ResumeError::Unreadable(CheckpointError::BothRefused { .. })), "{e}");
    let text = e.to_string();
    assert!(
        text.contains(&dir.checkpoint().display().to_string()) && text.contains(&prev.display().to_string()),
        "{text}"
    );
}

#[test]
fn a_checkpoint_past_the_asked_length_is_refused() {
    let dir = scratch("past");
    two_generations(&dir, &TrainConfig::small());
    let e = decide(&dir, &ResumePolicy::REQUIRE, None, Some(3)).unwrap_err();
    assert!(matches!(e, ResumeError::PastEnd { iteration: 4, target: 3, .. }), "{e}");
}

#[test]
fn a_finished_run_is_kept_at_its_length_and_resumed_for_a_longer_one() {
    let dir = scratch("finished");
    let small = TrainConfig { iterations: 4, ..TrainConfig::small() };
    two_generations(&dir, &small);
    let summary = RunSummary {
        iterations: 4,
        texels: 1,
        gaussians: 1,
        parameters: 1,
        image: (8, 8),
        loss_start: 1.0,
        loss_end: 0.5,
        eval_split: "novel_view".into(),
        eval_views: 1,
        eval_psnr: 20.0,
        constant_psnr: 10.0,
        novel_expression_psnr: None,
        train_seconds: 1.0,
        ms_per_iteration: 1.0,
        host_wait_share: 0.5,
        record_ms_per_iteration: 0.1,
        targets: "resident".into(),
        targets_ms_per_iteration: 0.0,
        bin_growths: 0,
        stages: Vec::new(),
    };
    std::fs::write(dir.summary(), serde_json::to_string(&summary).unwrap()).unwrap();
    match decide(&dir, &ResumePolicy::IDEMPOTENT, Some(&small), None).unwrap() {
        Start::Finished(s) => assert_eq!(s.iterations, 4),
        other => panic!("expected the finished run kept, got {other:?}"),
    }
    // Without `keep_finished` (train --resume), and for a longer run, it resumes.
    assert!(matches!(decide(&dir, &ResumePolicy::REQUIRE, None, None).unwrap(), Start::Resume(_)));
    let r = resumed(decide(&dir, &ResumePolicy::IDEMPOTENT, Some(&small), Some(8)).unwrap());
    assert_eq!((r.checkpoint.iteration, r.config.iterations), (4, 8));
}
