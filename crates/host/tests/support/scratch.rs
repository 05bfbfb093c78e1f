//! A test's scratch folder: emptied when made, removed when the test is done, kept when it
//! fails (to look into). Recordings, footage and track files of every run were left behind
//! before: gigabytes in the system's temp folder after a day of test runs.

// Each test binary uses a part of this module.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The folder `PREFIX-PID` in the system's temp folder for the files a test process's tests
/// share, made at the first use. The folders of earlier runs (their processes gone) are
/// removed then, so no more than the last failed run's stay behind. Where processes cannot
/// be looked up (no `/proc`), none is removed.
pub fn process_folder(prefix: &str) -> PathBuf {
    use std::sync::Mutex;
    static SWEPT: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let temp = std::env::temp_dir();
    let own = std::process::id();
    let mut swept = SWEPT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if !swept.iter().any(|p| p == prefix) && Path::new("/proc/self").exists() {
        for entry in std::fs::read_dir(&temp).into_iter().flatten().flatten() {
            let name = entry.file_name();
            let pid = name.to_str().and_then(|n| n.strip_prefix(prefix)?.strip_prefix('-')?.parse::<u32>().ok());
            if let Some(pid) = pid.filter(|&p| p != own && !Path::new("/proc").join(p.to_string()).exists()) {
                let _ = std::fs::remove_dir_all(temp.join(format!("{prefix}-{pid}")));
            }
        }
        swept.push(prefix.to_string());
    }
    let dir = temp.join(format!("{prefix}-{own}"));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    dir
}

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
