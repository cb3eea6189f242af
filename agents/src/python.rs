//! Which Python to run for the parts of cpggym that live there (Ray's client, MuJoCo).

use std::path::{Path, PathBuf};

/// `$CPGGYM_PYTHON`; else the `python` of the virtualenv this binary was started from
/// (the set-up script links it there), or of `$CPGGYM_VENV`; else `python3` from PATH.
pub fn interpreter() -> PathBuf {
    if let Some(p) = std::env::var_os("CPGGYM_PYTHON").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let mut dirs: Vec<PathBuf> = Vec::new();
    // argv[0], not current_exe: the latter resolves the venv's link to the target folder.
    if let Some(arg0) = std::env::args_os().next().map(PathBuf::from) {
        if arg0.components().count() > 1 {
            if let Some(d) = arg0.parent() {
                dirs.push(d.to_path_buf());
            }
        }
    }
    if let Some(v) = std::env::var_os("CPGGYM_VENV") {
        dirs.push(Path::new(&v).join("bin"));
    }
    dirs.into_iter().map(|d| d.join("python")).find(|p| p.is_file()).unwrap_or_else(|| PathBuf::from("python3"))
}
