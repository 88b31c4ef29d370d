//! The README's per-run tables are `ovi ledger table`'s output on the committed ledger:
//! each table follows the command that prints it, written in backticks, and each of its
//! rows must be a row that command prints now. A run added to the ledger after the README
//! was written is not yet a row of it, so rows may be missing; a row that differs from
//! the ledger, or a header that differs from the command's, fails.

mod common;
use std::path::Path;

#[test]
fn the_readmes_run_tables_are_the_ledgers() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let lines: Vec<&str> = readme.lines().collect();
    let mut checked = 0;
    for (k, line) in lines.iter().enumerate() {
        let Some(start) = line.find("`ovi ledger table ") else {
            continue;
        };
        let command = &line[start + 1..];
        let command = &command[..command.find('`').expect("the command's closing backtick")];
        let args: Vec<&str> = command.split_whitespace().skip(1).collect();
        let table: Vec<&str> = lines[k + 1..]
            .iter()
            .skip_while(|l| !l.starts_with('|'))
            .take_while(|l| l.starts_with('|'))
            .copied()
            .collect();
        assert!(table.len() > 2, "no table after `{command}`");
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_ovi"))
            .args(&args)
            .current_dir(&root)
            .output()
            .expect("ovi runs");
        assert!(o.status.success(), "{command}: {}", common::stderr(&o));
        let out = String::from_utf8(o.stdout).unwrap();
        let printed: Vec<&str> = out.lines().collect();
        assert_eq!(table[..2], printed[..2], "the header of `{command}`");
        for row in &table[2..] {
            assert!(
                printed.contains(row),
                "README row\n{row}\nis not printed by `{command}`:\n{out}"
            );
        }
        checked += 1;
    }
    assert!(
        checked > 0,
        "the README names no `ovi ledger table` command"
    );
}
