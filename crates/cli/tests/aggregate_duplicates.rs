//! `ovi aggregate` counts each run once (issue 18, case 14): a run listed twice in
//! `sweep.json`, or a run directory copied in as another seed, is refused with exit 2
//! naming it, instead of passing for an extra seed.

use serde_json::Value;

mod common;
use common::ovi;

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn duplicated_and_copied_runs_are_refused() {
    let s = std::env::temp_dir().join(format!("ovi-agg-dup-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&s);
    let ss = s.to_str().unwrap();
    let o = ovi(&[
        "sweep",
        "--preset",
        "matrix-ovi/vdn",
        "--seeds",
        "2",
        "--set",
        "run.t_max=100",
        "--out",
        ss,
        "--run",
        "local",
        "--jobs",
        "1",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = ovi(&["aggregate", ss]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let path = s.join("sweep.json");
    let original = std::fs::read_to_string(&path).unwrap();

    // The same entry twice.
    let mut doc: Value = serde_json::from_str(&original).unwrap();
    let first = doc["runs"][0].clone();
    doc["runs"].as_array_mut().unwrap().push(first);
    std::fs::write(&path, doc.to_string()).unwrap();
    let o = ovi(&["aggregate", ss]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("listed twice"), "{err}");

    // seed0 copied in as seed 2.
    copy_dir(&s.join("base/seed0"), &s.join("base/seed2"));
    let mut doc: Value = serde_json::from_str(&original).unwrap();
    let mut extra = doc["runs"][0].clone();
    extra["seed"] = 2.into();
    extra["dir"] = "base/seed2".into();
    doc["runs"].as_array_mut().unwrap().push(extra);
    std::fs::write(&path, doc.to_string()).unwrap();
    let o = ovi(&["aggregate", ss]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("holds a run of seed 0"), "{err}");
    let _ = std::fs::remove_dir_all(&s);
}
