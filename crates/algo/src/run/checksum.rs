//! Checkpoint integrity: `checkpoint/checksums.json` records the size and CRC-64 of every
//! other file of the checkpoint, written last; [`verify`] checks them before a byte of the
//! checkpoint is parsed, so a flipped bit, a truncated or extended file, or a file added
//! or removed after the checkpoint was written is an error naming the file. Sizes are
//! compared before anything is read, so a file grown to 100 GB is refused unread.
//!
//! A checkpoint written before checksums existed (no `checksums.json`) is loaded without
//! this check; its files are still validated field by field.

use super::RunError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::Read;
use std::path::Path;

/// The manifest's file name inside a checkpoint directory.
pub const MANIFEST: &str = "checksums.json";

/// The format tag of the manifest.
const FORMAT: &str = "ovi-checksums/1";

/// A manifest larger than this is refused unread (a real one is a few hundred bytes).
const MAX_MANIFEST: u64 = 1 << 20;

/// One file's record.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileSum {
    /// Its size in bytes.
    pub bytes: u64,
    /// Its CRC-64 (ECMA-182, as in xz), 16 hex digits.
    pub crc64: String,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    format: String,
    files: BTreeMap<String, FileSum>,
}

const POLY: u64 = 0xC96C_5795_D787_0F42;

const TABLE: [u64; 256] = {
    let mut t = [0u64; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u64;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 == 1 { (c >> 1) ^ POLY } else { c >> 1 };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// A running CRC-64/XZ.
#[derive(Clone, Copy, Debug)]
pub struct Crc64(u64);

impl Default for Crc64 {
    fn default() -> Self {
        Crc64(!0)
    }
}

impl Crc64 {
    /// Adds bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        let mut c = self.0;
        for &b in bytes {
            c = TABLE[((c ^ b as u64) & 0xff) as usize] ^ (c >> 8);
        }
        self.0 = c;
    }

    /// The checksum of everything added.
    pub fn finish(self) -> u64 {
        !self.0
    }
}

/// The CRC-64 of `bytes`.
pub fn crc64(bytes: &[u8]) -> u64 {
    let mut c = Crc64::default();
    c.update(bytes);
    c.finish()
}

/// The size and CRC-64 of a file, read in 64 KiB pieces.
fn file_sum(path: &Path) -> std::io::Result<FileSum> {
    let mut f = File::open(path)?;
    let mut c = Crc64::default();
    let mut buf = vec![0u8; 1 << 16];
    let mut bytes = 0u64;
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        c.update(&buf[..n]);
        bytes += n as u64;
    }
    Ok(FileSum {
        bytes,
        crc64: format!("{:016x}", c.finish()),
    })
}

/// The regular files of a checkpoint directory other than the manifest, by name.
fn files_of(dir: &Path) -> Result<Vec<String>, RunError> {
    let mut names = Vec::new();
    for e in fs::read_dir(dir).map_err(super::io_err(dir))? {
        let e = e.map_err(super::io_err(dir))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if name != MANIFEST {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

/// Writes the manifest of every file now in `dir` (call it after the last file is written).
pub fn write_manifest(dir: &Path) -> Result<(), RunError> {
    let mut files = BTreeMap::new();
    for name in files_of(dir)? {
        let path = dir.join(&name);
        files.insert(name, file_sum(&path).map_err(super::io_err(&path))?);
    }
    let m = Manifest {
        format: FORMAT.into(),
        files,
    };
    let text = serde_json::to_string_pretty(&m).expect("json") + "\n";
    ovi_nn::checkpoint::write_atomic(&dir.join(MANIFEST), text.as_bytes())?;
    Ok(())
}

/// Checks every file of the checkpoint `dir` against its manifest. Returns whether there
/// was a manifest to check (`false` for a checkpoint written before checksums).
pub fn verify(dir: &Path) -> Result<bool, RunError> {
    let path = dir.join(MANIFEST);
    let corrupt = |file: &str, message: String| RunError::Corrupt {
        path: dir.join(file),
        message,
    };
    let meta = match fs::metadata(&path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(RunError::Io { path, source: e }),
    };
    if meta.len() > MAX_MANIFEST {
        return Err(corrupt(
            MANIFEST,
            format!(
                "{} bytes, over the {MAX_MANIFEST}-byte limit of a manifest",
                meta.len()
            ),
        ));
    }
    let text = fs::read_to_string(&path).map_err(super::io_err(&path))?;
    let m: Manifest = serde_json::from_str(&text).map_err(|e| corrupt(MANIFEST, e.to_string()))?;
    if m.format != FORMAT {
        return Err(corrupt(
            MANIFEST,
            format!(
                "format {}, expected {FORMAT}",
                super::config_diff::elide(&m.format, 40)
            ),
        ));
    }
    let present = files_of(dir)?;
    for name in &present {
        if !m.files.contains_key(name) {
            return Err(corrupt(
                name,
                "not part of the checkpoint as written (not in checksums.json)".into(),
            ));
        }
    }
    for (name, want) in &m.files {
        let file = dir.join(name);
        if name.contains(['/', '\\']) || name == ".." || !present.contains(name) {
            return Err(corrupt(
                name,
                "missing: checksums.json lists it but the checkpoint has no such file".into(),
            ));
        }
        // Sizes first: a file that grew is refused before it is read.
        let len = fs::metadata(&file).map_err(super::io_err(&file))?.len();
        if len != want.bytes {
            return Err(corrupt(
                name,
                format!(
                    "{len} bytes, but the checkpoint wrote {} (truncated, extended or replaced \
                     since)",
                    want.bytes
                ),
            ));
        }
        let got = file_sum(&file).map_err(super::io_err(&file))?;
        if got != *want {
            return Err(corrupt(
                name,
                format!(
                    "checksum mismatch (crc64 {}, the checkpoint wrote {}): the file was damaged \
                     or changed after it was written",
                    got.crc64,
                    super::config_diff::elide(&want.crc64, 20)
                ),
            ));
        }
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc64_matches_the_standard_check_value() {
        // The check value of CRC-64/XZ over "123456789".
        assert_eq!(crc64(b"123456789"), 0x995D_C9BB_DF19_39FA);
        let mut c = Crc64::default();
        c.update(b"1234");
        c.update(b"56789");
        assert_eq!(c.finish(), crc64(b"123456789"));
    }

    #[test]
    fn every_change_to_a_checkpoint_is_named() {
        let dir = std::env::temp_dir().join(format!("ovi-crc-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        fs::write(dir.join("a.bin"), [1u8, 2, 3, 4]).unwrap();
        fs::write(dir.join("b.json"), "{}").unwrap();
        assert!(!verify(&dir).unwrap(), "no manifest yet");
        write_manifest(&dir).unwrap();
        assert!(verify(&dir).unwrap());
        let msg = |d: &Path| verify(d).unwrap_err().to_string();
        fs::write(dir.join("a.bin"), [1u8, 2, 7, 4]).unwrap();
        assert!(
            msg(&dir).contains("a.bin: checksum mismatch"),
            "{}",
            msg(&dir)
        );
        fs::write(dir.join("a.bin"), [1u8, 2, 3, 4, 5]).unwrap();
        assert!(msg(&dir).contains("a.bin: 5 bytes, but the checkpoint wrote 4"));
        fs::write(dir.join("a.bin"), [1u8, 2, 3, 4]).unwrap();
        fs::write(dir.join("c"), "").unwrap();
        assert!(msg(&dir).contains("c: not part of the checkpoint"));
        fs::remove_file(dir.join("c")).unwrap();
        fs::remove_file(dir.join("b.json")).unwrap();
        assert!(msg(&dir).contains("b.json: missing"));
        fs::remove_dir_all(&dir).unwrap();
    }
}
