//! Files written whole or not at all: through a temporary file beside the target and a rename, so
//! a reader (or a crash) never sees half a map.

use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` via `path` + ".tmp" and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    #[test]
    fn writes_the_whole_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("m.toml");
        super::write_atomic(&p, b"name = \"x\"\n").unwrap();
        super::write_atomic(&p, b"name = \"y\"\n").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"name = \"y\"\n");
        assert!(!dir.join("m.toml.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
