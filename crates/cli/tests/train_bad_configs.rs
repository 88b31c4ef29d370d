//! `ovi train` refuses bad input: every case exits with status 2, names the offending
//! dotted key on stderr, and creates no run directory. An existing non-empty run directory
//! is refused without `--force`.

use std::path::Path;
use std::process::{Command, Output};

fn ovi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ovi"))
}

/// Where a case's config comes from.
enum Source {
    /// A built-in preset with `--set` overrides.
    Preset(&'static str, &'static [&'static str]),
    /// A config file with this text.
    File(&'static str),
    /// Raw arguments after `train`.
    Args(&'static [&'static str]),
}

struct Case {
    name: &'static str,
    source: Source,
    /// What stderr must contain (the dotted key, or for syntax errors the bad line).
    names: &'static str,
}

const MATRIX: &str = "matrix-ovi/qmix-ovi";
const PP: &str = "pred-prey/qmix-ovi";

const GOOD_ENV: &str = "[env]\nkind = \"matrix\"\npayoff = [[8, -12], [-12, 6]]\n";

fn cases() -> Vec<Case> {
    use Source::*;
    let c = |name, source, names| Case {
        name,
        source,
        names,
    };
    vec![
        c("unknown top-level key", Preset(MATRIX, &["bogus=1"]), "bogus"),
        c(
            "unknown key in [learner]",
            Preset(MATRIX, &["learner.bogus=1"]),
            "learner.bogus",
        ),
        c(
            "unknown key in [run]",
            Preset(MATRIX, &["run.bogus=1"]),
            "run.bogus",
        ),
        c(
            "unknown key in [env]",
            Preset(MATRIX, &["env.bogus=1"]),
            "env.bogus",
        ),
        c(
            "unknown key in a file's [env]",
            File("[env]\nkind = \"matrix\"\npayoff = [[1]]\ncolour = 3\n[learner]\nalgo = \"qmix\"\n"),
            "env.colour",
        ),
        c(
            "unknown table",
            File("[env]\nkind = \"matrix\"\npayoff = [[1]]\n[learner]\nalgo = \"qmix\"\n[extra]\na = 1\n"),
            "extra",
        ),
        c(
            "wrong type: string for a number",
            Preset(MATRIX, &["learner.ovi.beta=abc"]),
            "learner.ovi.beta",
        ),
        c(
            "wrong type: float for an integer",
            Preset(MATRIX, &["learner.batch_size=1.5"]),
            "learner.batch_size",
        ),
        c(
            "wrong type: negative for an unsigned",
            Preset(MATRIX, &["run.checkpoint_interval=-1"]),
            "run.checkpoint_interval",
        ),
        c(
            "wrong type: string env count",
            Preset(PP, &["env.n_agents=\"many\""]),
            "env.n_agents",
        ),
        c(
            "wrong type: a table for a number",
            Preset(MATRIX, &["learner.ovi.beta.x=3"]),
            "learner.ovi.beta",
        ),
        c("beta above 1", Preset(MATRIX, &["learner.ovi.beta=1.5"]), "learner.ovi.beta"),
        c("beta below 0", Preset(MATRIX, &["learner.ovi.beta=-0.1"]), "learner.ovi.beta"),
        c("beta NaN", Preset(MATRIX, &["learner.ovi.beta=nan"]), "learner.ovi.beta"),
        c("lambda above 1", Preset(MATRIX, &["learner.ovi.lambda=2"]), "learner.ovi.lambda"),
        c(
            "lambda below 0",
            Preset(MATRIX, &["learner.ovi.lambda=-0.5"]),
            "learner.ovi.lambda",
        ),
        c("negative learning rate", Preset(MATRIX, &["learner.lr=-1e-3"]), "learner.lr"),
        c("zero learning rate", Preset(MATRIX, &["learner.lr=0"]), "learner.lr"),
        c("infinite learning rate", Preset(MATRIX, &["learner.lr=inf"]), "learner.lr"),
        c("gamma above 1", Preset(MATRIX, &["learner.gamma=1.01"]), "learner.gamma"),
        c(
            "negative KL coefficient",
            Preset(MATRIX, &["learner.ovi.kl_coef=-1"]),
            "learner.ovi.kl_coef",
        ),
        c(
            "tabular alpha above 1",
            Preset(MATRIX, &["learner.tabular.alpha=2"]),
            "learner.tabular.alpha",
        ),
        c(
            "payoff of the wrong shape",
            Preset(MATRIX, &["env.payoff=[[1, 2, 3], [4, 5, 6]]"]),
            "env.payoff",
        ),
        c(
            "ragged payoff",
            Preset(MATRIX, &["env.payoff=[[1, 2], [3, 4, 5]]"]),
            "env.payoff[1]",
        ),
        c(
            "payoff that is a number",
            Preset(MATRIX, &["env.payoff=5"]),
            "env.payoff",
        ),
        c(
            "payoff that is a string",
            Preset(MATRIX, &["env.payoff=\"big\""]),
            "env.payoff",
        ),
        c(
            "empty payoff",
            Preset(MATRIX, &["env.payoff=[]"]),
            "env.payoff",
        ),
        c(
            "NaN reward",
            Preset(MATRIX, &["env.payoff=[[nan, 2], [3, 4]]"]),
            "env.payoff[0][0]",
        ),
        c(
            "infinite reward",
            Preset(MATRIX, &["env.payoff=[[1, 2], [3, -inf]]"]),
            "env.payoff[1][1]",
        ),
        c(
            "NaN capture reward",
            Preset(PP, &["env.capture_reward=nan"]),
            "env.capture_reward",
        ),
        c("zero predators", Preset(PP, &["env.n_agents=0"]), "env.n_agents"),
        c(
            "zero agents in a matrix game",
            Preset(MATRIX, &["env.n_agents=0"]),
            "env.n_agents",
        ),
        c(
            "more entities than cells",
            Preset(PP, &["env.n_agents=60", "env.n_prey=60"]),
            "env.n_prey",
        ),
        c(
            "zero episode limit",
            Preset(PP, &["env.episode_limit=0"]),
            "env.episode_limit",
        ),
        c(
            "unknown environment kind",
            Preset(MATRIX, &["env.kind=chess"]),
            "env.kind",
        ),
        c(
            "missing environment kind",
            File("[env]\npayoff = [[1]]\n[learner]\nalgo = \"qmix\"\n"),
            "env.kind",
        ),
        c(
            "epsilon_finish above epsilon_start",
            Preset(MATRIX, &["learner.epsilon_start=0.5", "learner.epsilon_finish=0.9"]),
            "learner.epsilon_finish",
        ),
        c(
            "zero epsilon anneal time",
            Preset(MATRIX, &["learner.epsilon_anneal_time=0"]),
            "learner.epsilon_anneal_time",
        ),
        c(
            "zero batch size",
            Preset(MATRIX, &["learner.batch_size=0"]),
            "learner.batch_size",
        ),
        c(
            "batch larger than the buffer",
            Preset(MATRIX, &["learner.buffer_size=16", "learner.batch_size=32"]),
            "learner.batch_size",
        ),
        c(
            "zero target update interval",
            Preset(MATRIX, &["learner.target_update_interval=0"]),
            "learner.target_update_interval",
        ),
        c(
            "zero agent width",
            Preset(MATRIX, &["learner.agent_hidden=0"]),
            "learner.agent_hidden",
        ),
        c(
            "three hypernet layers",
            Preset(MATRIX, &["learner.hypernet_layers=3"]),
            "learner.hypernet_layers",
        ),
        c(
            "zero QPLEX attention layers",
            Preset("matrix-ovi/qplex-ovi", &["learner.qplex.adv_hypernet_layers=0"]),
            "learner.qplex.adv_hypernet_layers",
        ),
        c(
            "unknown algorithm",
            Preset(MATRIX, &["learner.algo=no-such-learner"]),
            "learner.algo",
        ),
        c(
            "unknown joint kind",
            Preset(MATRIX, &["learner.ovi.joint=table"]),
            "learner.ovi.joint",
        ),
        c(
            "unknown instructor input",
            Preset(MATRIX, &["learner.ovi.instructor_input=history"]),
            "learner.ovi.instructor_input",
        ),
        c(
            "unknown optimiser",
            Preset(MATRIX, &["learner.optimizer=sgd"]),
            "learner.optimizer",
        ),
        c(
            "tabular OVI on predator-prey",
            Preset(PP, &["learner.algo=tabular-ovi"]),
            "learner.algo",
        ),
        c("zero t_max", Preset(MATRIX, &["run.t_max=0"]), "run.t_max"),
        c(
            "zero test interval",
            Preset(MATRIX, &["run.test_interval=0"]),
            "run.test_interval",
        ),
        c(
            "zero test episodes",
            Preset(MATRIX, &["run.test_episodes=0"]),
            "run.test_episodes",
        ),
        c("negative seed", Preset(MATRIX, &["seed=-1"]), "seed"),
        c(
            "TOML syntax error",
            File("[env]\nkind = \"matrix\"\npayoff = [[1]]\n[learner]\nbeta = = 0.1\n"),
            "beta = = 0.1",
        ),
        c(
            "a key of the flat [learner] table, with --set",
            Preset(MATRIX, &["learner.beta=0.3"]),
            "`learner.beta` moved to `learner.ovi.beta`",
        ),
        c(
            "a key of the flat [learner] table, in a file",
            File("[env]\nkind = \"matrix\"\npayoff = [[1]]\n[learner]\nalgo = \"qmix-ovi\"\nbeta = 0.3\n"),
            "`learner.beta` moved to `learner.ovi.beta`",
        ),
        c(
            "a renamed MAVEN key",
            Preset("matrix-ovi/maven", &["learner.maven_z_policy=uniform"]),
            "`learner.maven_z_policy` moved to `learner.maven.z_policy`",
        ),
        c(
            "unknown key in [learner.ovi]",
            Preset(MATRIX, &["learner.ovi.bta=0.3"]),
            "learner.ovi.bta",
        ),
        c(
            "unknown key in a file's [learner.maven]",
            File("[env]\nkind = \"matrix\"\npayoff = [[1]]\n[learner]\nalgo = \"maven\"\n[learner.maven]\nnoise = 2\n"),
            "learner.maven.noise",
        ),
        c("missing [env]", File("[learner]\nalgo = \"qmix\"\n"), "`env`"),
        c("missing [learner]", File(GOOD_ENV), "`learner`"),
        c(
            "--set without =",
            Preset(MATRIX, &["learner.ovi.beta"]),
            "learner.ovi.beta",
        ),
        c(
            "--set with an empty key segment",
            Preset(MATRIX, &["learner..beta=0.1"]),
            "learner..beta",
        ),
        c(
            "--set into a value",
            Preset(MATRIX, &["learner=3"]),
            "learner",
        ),
        c(
            "unknown preset",
            Args(&["--preset", "matrix-ovi/no-such-learner"]),
            "matrix-ovi/no-such-learner",
        ),
        c(
            "missing config file",
            Args(&["--config", "/nonexistent/ovi.toml"]),
            "/nonexistent/ovi.toml",
        ),
        c("neither preset nor config", Args(&[]), "--preset"),
    ]
}

fn run_case(case: &Case, dir: &Path, k: usize) -> (Output, std::path::PathBuf) {
    let out = dir.join(format!("run{k}"));
    let mut cmd = ovi();
    cmd.arg("train").arg("--quiet").arg("--out").arg(&out);
    match &case.source {
        Source::Preset(p, sets) => {
            cmd.args(["--preset", p]);
            for s in *sets {
                cmd.args(["--set", s]);
            }
        }
        Source::File(text) => {
            let path = dir.join(format!("case{k}.toml"));
            std::fs::write(&path, text).unwrap();
            cmd.arg("--config").arg(path);
        }
        Source::Args(a) => {
            cmd.args(*a);
        }
    }
    (cmd.output().expect("ovi runs"), out)
}

#[test]
fn every_bad_config_exits_2_names_its_key_and_creates_no_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let cases = cases();
    assert!(cases.len() >= 25);
    let mut failures = Vec::new();
    for (k, case) in cases.iter().enumerate() {
        let (o, out) = run_case(case, dir.path(), k);
        let stderr = String::from_utf8_lossy(&o.stderr);
        if o.status.code() != Some(2) {
            failures.push(format!(
                "{}: exit {:?}: {stderr}",
                case.name,
                o.status.code()
            ));
        } else if !stderr.contains(case.names) {
            failures.push(format!(
                "{}: stderr does not name `{}`: {stderr}",
                case.name, case.names
            ));
        }
        if out.exists() {
            failures.push(format!("{}: created {}", case.name, out.display()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn env_errors_name_their_key_once() {
    // The environment's own message already starts with the key; it is not repeated.
    let dir = tempfile::tempdir().unwrap();
    let case = Case {
        name: "ragged",
        source: Source::Preset(MATRIX, &["env.payoff=[[1, 2], [3, 4, 5]]"]),
        names: "env.payoff[1]",
    };
    let (o, _) = run_case(&case, dir.path(), 0);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(stderr.matches(case.names).count(), 1, "{stderr}");
}

const SHORT: &[&str] = &[
    "--preset",
    "matrix-ovi/vdn",
    "--set",
    "run.t_max=50",
    "--set",
    "run.test_interval=50",
    "--set",
    "learner.batch_size=4",
    "--quiet",
];

#[test]
fn an_existing_run_directory_is_refused_without_force_and_replaced_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    std::fs::create_dir(&out).unwrap();
    // An empty directory is fine.
    let o = ovi()
        .arg("train")
        .args(SHORT)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first = std::fs::read(out.join("metrics.jsonl")).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    // A non-empty one is refused and left alone.
    let o = ovi()
        .arg("train")
        .args(SHORT)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("--force"), "{stderr}");
    assert!(out.join("notes.txt").exists());
    // --force starts over, removing only what ovi wrote (issue 18: the user's files stay).
    let o = ovi()
        .arg("train")
        .args(SHORT)
        .arg("--out")
        .arg(&out)
        .arg("--force")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    assert_eq!(std::fs::read(out.join("metrics.jsonl")).unwrap(), first);
}

#[test]
fn force_never_deletes_a_directory_that_is_not_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("precious");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("thesis.tex"), "years of work").unwrap();
    let o = ovi()
        .arg("train")
        .args(SHORT)
        .arg("--out")
        .arg(&out)
        .arg("--force")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("not a run directory"), "{stderr}");
    assert!(out.join("thesis.tex").exists());
    assert!(!out.join("config.toml").exists());
}
