//! A test's scratch folder: emptied when made, removed when the test is done, kept when it
//! fails (to look into). Recordings, footage and track files of every run were left behind
//! before: gigabytes in the system's temp folder after a day of test runs.

use std::path::{Path, PathBuf};

/// The folder `name` in the system's temp folder, removed when dropped outside a panic.
pub struct Scratch(PathBuf);

impl Scratch {
    /// Makes the folder, empty.
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        Scratch(dir)
    }
}

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
