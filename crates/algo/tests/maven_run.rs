//! MAVEN inside the training loop (docs/reference/maven.md §1, §4; checklist 2, 10, 11, 12): z is drawn
//! once per episode and recorded at its start, the rollout cadence with
//! `batch_size_run`, target copies, the z policy trained on training rollouts only, the
//! test blocks' keys, exact resume, and the configs' validation.

use ovi_algo::config::Config;
use ovi_algo::maven::{Maven, MavenActor, MavenBatch};
use ovi_algo::run::{create_run_dir, Run, RunLock};
use ovi_algo::runner::{run_episode, Actor};
use ovi_algo::{overrides, presets, seeds};
use ovi_tape::{Mat, Tape};
use rand::RngCore;
use std::path::PathBuf;

fn config(preset: &str, sets: &[&str]) -> Config {
    let mut t = presets::table(preset).expect("preset");
    for s in sets {
        overrides::apply(&mut t, s).expect("override");
    }
    Config::from_table(t).expect("valid")
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ovi-maven-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Records the z the actor holds at every step.
struct Recording<'a> {
    inner: MavenActor<'a>,
    seen: Vec<Option<usize>>,
}

impl Actor for Recording<'_> {
    fn reset(&mut self, n: usize) {
        self.inner.reset(n);
    }
    fn utilities(&mut self, inputs: &Mat) -> Mat {
        let q = self.inner.utilities(inputs);
        self.seen.push(self.inner.z());
        q
    }
    fn begin_episode(&mut self, s0: &[f32], rng: &mut dyn RngCore) {
        self.inner.begin_episode(s0, rng);
    }
    fn episode_noise(&self) -> Option<Vec<f32>> {
        self.inner.episode_noise()
    }
}

#[test]
fn z_is_drawn_once_per_episode_and_every_step_uses_it() {
    let cfg = config(
        "pred-prey/maven",
        &[
            "env.rows=5",
            "env.cols=5",
            "env.n_agents=3",
            "env.n_prey=2",
            "env.episode_limit=12",
            "learner.agent_hidden=8",
        ],
    );
    let mut env = cfg.env.build().unwrap();
    let spec = env.spec();
    let m = Maven::new(&cfg.learner, spec, 0);
    let mut zs = Vec::new();
    for k in 0..12 {
        let mut rec = Recording {
            inner: m.maven_actor(),
            seen: Vec::new(),
        };
        let mut rng = seeds::rng(1, seeds::Stream::Explore, k);
        let (ep, _) = run_episode(env.as_mut(), &mut rec, k, 0.0, &mut rng).unwrap();
        let z = ovi_algo::maven::z_index(&ep, 2);
        assert_eq!(rec.seen.len(), ep.len);
        assert!(
            rec.seen.iter().all(|&s| s == Some(z)),
            "{:?} vs {z}",
            rec.seen
        );
        // The learner's unroll with the recorded z (slot 0) reproduces the greedy actions.
        let mb = MavenBatch::from_episodes(&[&ep], spec, 2);
        let mut tape = Tape::new();
        tape.set_grad_enabled(false);
        let p = m.params().bind(&mut tape);
        let l = m.losses(&mut tape, &p, &mb);
        for t in 0..ep.len {
            let greedy = ovi_algo::batch::argmax_masked(tape.value(l.q[t]), &mb.batch.avail[t]);
            assert_eq!(greedy, mb.batch.actions[t], "step {t}");
        }
        zs.push(z);
    }
    assert!(zs.contains(&0) && zs.contains(&1), "both z occur: {zs:?}");
}

#[test]
fn a_rollout_of_batch_size_run_episodes_gives_one_update_and_trains_pi_z_once() {
    let cfg = config(
        "matrix-ovi/maven-hier",
        &[
            "learner.batch_size_run=8",
            "run.t_max=400",
            "run.test_interval=40",
            "run.test_episodes=3",
            "run.checkpoint_interval=0",
        ],
    );
    let d = dir("cadence");
    let _lock = RunLock::acquire(&d).unwrap();
    create_run_dir(&cfg, &_lock, false).unwrap();
    let mut run = Run::start(cfg, &d).unwrap();
    run.run_to_end(&mut |_| {}).unwrap();
    // 50 rollouts of 8 one-step episodes; the learner starts once 32 are stored.
    assert_eq!((run.state.episode, run.state.updates), (400, 47));
    // Targets copied when 200 episodes have passed since the last copy: at 200 and 400.
    assert_eq!(run.learner.last_target_update(), 400);
    let Some(m) = run.learner.downcast_ref::<Maven>() else {
        panic!("MAVEN")
    };
    let lz = m.sampler().learned().expect("π_z");
    // One z-policy update per training rollout; the test episodes add nothing.
    assert!(run.state.test_episodes >= 11 * 6);
    assert_eq!(
        (lz.rollouts, lz.fifo.len(), lz.opt.steps()),
        (50, 400, 8 * 50)
    );
    let text = std::fs::read_to_string(d.join("metrics.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    for key in [
        "test_return_mean",
        "test_return_z15_mean",
        "test_return_zmax",
        "test_uni_return_mean",
        "test_uni_return_z0_mean",
        "test_uni_return_zmax",
        "discrim_loss",
        "bandit_entropy",
        "td_error_abs",
    ] {
        assert!(last.get(key).is_some(), "no {key} in {last}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn uniform_maven_logs_return_per_z_without_a_uniform_block() {
    let cfg = config(
        "matrix-ovi/maven",
        &["run.t_max=100", "run.test_interval=50"],
    );
    let d = dir("uniform");
    let _lock = RunLock::acquire(&d).unwrap();
    create_run_dir(&cfg, &_lock, false).unwrap();
    let mut run = Run::start(cfg, &d).unwrap();
    run.run_to_end(&mut |_| {}).unwrap();
    let text = std::fs::read_to_string(d.join("metrics.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert!(last.get("test_return_z1_mean").is_some());
    assert!(last.get("test_uni_return_mean").is_none());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_resumed_maven_run_continues_exactly() {
    // The learned sampler's parameters, FIFO, optimiser and counter are checkpointed, and
    // the buffer keeps every episode's z.
    for preset in ["matrix-ovi/maven-hier", "matrix-ovi/maven"] {
        let sets = [
            "run.t_max=600",
            "run.test_interval=100",
            "run.checkpoint_interval=200",
            "run.test_episodes=4",
        ];
        let full = dir("full");
        let cfg = config(preset, &sets);
        let _lock = RunLock::acquire(&full).unwrap();
        create_run_dir(&cfg, &_lock, false).unwrap();
        Run::start(cfg.clone(), &full)
            .unwrap()
            .run_to_end(&mut |_| {})
            .unwrap();
        let cut = dir("cut");
        let _lock = RunLock::acquire(&cut).unwrap();
        create_run_dir(&cfg, &_lock, false).unwrap();
        // Interrupt the run 37 steps after its step-200 checkpoint (the work after the
        // checkpoint must be discarded by the resume).
        let mut run = Run::start(cfg, &cut).unwrap();
        let stopped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run.run_to_end(&mut |p| assert!(p.t_env < 237, "interrupted"))
        }));
        assert!(stopped.is_err());
        drop(run);
        let mut resumed = Run::resume(&cut).unwrap();
        resumed.run_to_end(&mut |_| {}).unwrap();
        let a = std::fs::read_to_string(full.join("metrics.jsonl")).unwrap();
        let b = std::fs::read_to_string(cut.join("metrics.jsonl")).unwrap();
        assert_eq!(a, b, "{preset}");
        for d in [full, cut] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}

#[test]
fn maven_keys_are_validated_by_name() {
    let bad = |set: &str| {
        let mut t = presets::table("matrix-ovi/maven").unwrap();
        overrides::apply(&mut t, set).unwrap();
        Config::from_table(t).unwrap_err().to_string()
    };
    for (set, key) in [
        ("learner.maven.noise_dim=0", "learner.maven.noise_dim"),
        ("learner.batch_size_run=0", "learner.batch_size_run"),
        ("learner.batch_size_run=6000", "learner.batch_size_run"),
        ("learner.maven.mi_loss=-1.0", "learner.maven.mi_loss"),
        (
            "learner.maven.bandit_epsilon=1.5",
            "learner.maven.bandit_epsilon",
        ),
        (
            "learner.maven.discrim_layers=0",
            "learner.maven.discrim_layers",
        ),
        (
            "learner.maven.z_policy=\"argmax\"",
            "learner.maven.z_policy",
        ),
    ] {
        let e = bad(set);
        assert!(e.contains(key), "{set}: {e}");
    }
    let mut t = presets::table("matrix-ovi/maven").unwrap();
    overrides::apply(&mut t, "learner.maven.rnn_discrim=true").unwrap();
    overrides::apply(&mut t, "learner.maven.mi_intrinsic=true").unwrap();
    let e = Config::from_table(t).unwrap_err().to_string();
    assert!(e.contains("learner.maven.mi_intrinsic"), "{e}");
    for p in [
        "matrix-ovi/maven",
        "matrix-ovi/maven-hier",
        "pred-prey/maven",
        "pred-prey/maven-hier",
        "smaclite-3m/maven",
        "smaclite-3m/maven-hier",
    ] {
        presets::config(p).unwrap_or_else(|e| panic!("{p}: {e}"));
    }
}
