//! A checkpoint read while its run writes the next one (`ovi eval` or `ovi render` on a
//! live run, or a second `ovi reproduce` reading its counters): the swap of `checkpoint.tmp/` into `checkpoint/` can replace the files
//! between the reader's reads. The reader must then read again, not report the half-swapped
//! checkpoint as corrupt, nor mix files of two checkpoints.

use ovi_algo::config::Config;
use ovi_algo::run::{create_run_dir, load_checkpoint, read_state, AnyLearner, Run, RunLock};
use ovi_algo::{overrides, presets};
use std::sync::atomic::{AtomicBool, Ordering};

fn config() -> Config {
    let mut t = presets::table("matrix-ovi/vdn").expect("preset");
    for s in [
        "run.t_max=600",
        "run.test_interval=10",
        "run.checkpoint_interval=10",
        "run.test_episodes=1",
    ] {
        overrides::apply(&mut t, s).expect("override");
    }
    Config::from_table(t).expect("valid")
}

#[test]
fn a_checkpoint_read_during_the_next_ones_swap_is_read_again() {
    let d = std::env::temp_dir().join(format!("ovi-ckpt-reader-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let cfg = config();
    let lock = RunLock::acquire(&d).unwrap();
    create_run_dir(&cfg, &lock, false).unwrap();
    let mut run = Run::start(cfg.clone(), &d).unwrap();
    let done = AtomicBool::new(false);
    let (loads, seen) = std::thread::scope(|s| {
        let reader = s.spawn(|| {
            let env = cfg.env.build().unwrap();
            let mut learner = AnyLearner::new(&cfg.learner, env.spec(), cfg.seed);
            let (mut loads, mut seen) = (0, std::collections::BTreeSet::new());
            while !done.load(Ordering::SeqCst) {
                match load_checkpoint(&d, &mut learner) {
                    Ok((state, buffer)) => {
                        // The counters and the buffer come from one checkpoint: a matrix
                        // game's episodes are one step each.
                        assert_eq!(state.t_env, state.last_ckpt_t, "{state:?}");
                        assert_eq!(buffer.len() as u64, state.episode, "{state:?}");
                        seen.insert(state.t_env);
                        loads += 1;
                    }
                    // Before the first checkpoint there is nothing to read.
                    Err(e) if seen.is_empty() && e.to_string().contains("no checkpoint") => {}
                    Err(e) => panic!("load {loads} failed while the run was writing: {e}"),
                }
                // The counters alone (what `ovi reproduce` checks of existing runs).
                match read_state(&d) {
                    Ok(state) => assert_eq!(state.t_env, state.last_ckpt_t, "{state:?}"),
                    Err(e) if seen.is_empty() && e.to_string().contains("no checkpoint") => {}
                    Err(e) => panic!("read_state failed while the run was writing: {e}"),
                }
            }
            (loads, seen)
        });
        let r = run.run_to_end(&mut |_| {});
        done.store(true, Ordering::SeqCst);
        r.unwrap();
        reader.join().unwrap()
    });
    drop(lock);
    // The reader overlapped many swaps (not a test of an idle checkpoint).
    assert!(
        seen.len() >= 20,
        "{loads} loads saw {} checkpoints",
        seen.len()
    );
    std::fs::remove_dir_all(&d).unwrap();
}
