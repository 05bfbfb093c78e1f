//! Hostile input: every parser on the fuzz targets' committed seeds (real outputs of our own
//! tools), the inputs that once broke them (`fuzz/regressions`), and thousands of
//! deterministic mutations of them (bit flips, truncations, splices, inserted bytes); then
//! damaged files through every command, which must end with status 0 or a one-line error,
//! never a panic (status 101) or a signal. The coverage-guided runs are `scripts/fuzz`.

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "support/scratch.rs"]
mod scratch;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .filter(|e| e.path().is_file())
                .map(|e| (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap()))
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

fn mutate(rng: &mut ChaCha8Rng, seed: &[u8], other: &[u8]) -> Vec<u8> {
    let mut v = seed.to_vec();
    match rng.random_range(0..5) {
        0 => {
            for _ in 0..rng.random_range(1..=8) {
                if !v.is_empty() {
                    let i = rng.random_range(0..v.len());
                    v[i] ^= 1 << rng.random_range(0..8);
                }
            }
        }
        1 => v.truncate(rng.random_range(0..=v.len())),
        2 => {
            let (a, b) = (rng.random_range(0..=v.len()), rng.random_range(0..=other.len()));
            v.truncate(a);
            v.extend_from_slice(&other[b..]);
        }
        3 => {
            let at = rng.random_range(0..=v.len());
            let junk: Vec<u8> = (0..rng.random_range(1..64)).map(|_| rng.random()).collect();
            v.splice(at..at, junk);
        }
        _ => {
            // A run of one byte value overwritten (zeros, 0xff: lengths and counts).
            if !v.is_empty() {
                let at = rng.random_range(0..v.len());
                let len = rng.random_range(1..=8).min(v.len() - at);
                let b = if rng.random_bool(0.5) { 0 } else { 0xff };
                v[at..at + len].iter_mut().for_each(|x| *x = b);
            }
        }
    }
    v
}

#[test]
fn every_parser_survives_mutated_seeds_and_past_crashes() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let regressions = files(&fuzz_dir().join("regressions"));
    for (name, target) in primas_host::hostile::TARGETS {
        let seeds = files(&fuzz_dir().join("seeds").join(name));
        assert!(!seeds.is_empty(), "no seeds for {name} in fuzz/seeds");
        let mut runs = 0;
        for (_, r) in regressions.iter().filter(|(f, _)| f.starts_with(name)) {
            target(r);
            runs += 1;
        }
        for (i, (_, seed)) in seeds.iter().enumerate() {
            target(seed);
            let other = &seeds[(i + 1) % seeds.len()].1;
            // Big seeds (recordings) get fewer mutations: the time stays a few seconds.
            let n = if seed.len() > 20_000 { 150 } else { 600 };
            for _ in 0..n {
                target(&mutate(&mut rng, seed, other));
                runs += 1;
            }
        }
        eprintln!("hostile {name}: {runs} inputs");
    }
}

#[test]
fn damaged_files_through_every_command_end_in_an_error_not_a_panic() {
    let primas = env!("CARGO_BIN_EXE_primas");
    let dir = scratch::Scratch::new(&format!("primas-hostile-{}", std::process::id()));
    let seeds = fuzz_dir().join("seeds");
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let cameras = std::fs::read(seeds.join("camera_file/primas.json")).unwrap()[1..].to_vec();
    let good_cameras = dir.join("cameras.json");
    std::fs::write(&good_cameras, &cameras).unwrap();
    let set = seeds.join("markerset/walk-set.json");
    let mut checked = 0;
    for round in 0..6 {
        let damaged = |rng: &mut ChaCha8Rng, seed: &Path, name: &str| {
            let bytes = std::fs::read(seed).unwrap();
            let path = dir.join(format!("{round}-{name}"));
            std::fs::write(&path, mutate(rng, &bytes, &bytes)).unwrap();
            path
        };
        let rec = damaged(&mut rng, &seeds.join("mcap_log/walk.mcap"), "walk.mcap");
        let tracks = damaged(&mut rng, &seeds.join("mcap_log/labelled.mcap"), "tracks.mcap");
        let c3d = damaged(&mut rng, &seeds.join("c3d/labelled.c3d"), "trial.c3d");
        let cams = damaged(&mut rng, &good_cameras, "cams.json");
        let bad_set = damaged(&mut rng, &set, "set.json");
        let out = |n: &str| dir.join(format!("{round}-out-{n}"));
        let s = |p: &Path| p.to_string_lossy().into_owned();
        let commands: Vec<Vec<String>> = vec![
            vec!["info".into(), s(&rec)],
            vec!["info".into(), s(&tracks), "--json".into()],
            vec![
                "reconstruct".into(),
                s(&rec),
                "--cameras".into(),
                s(&good_cameras),
                "--out".into(),
                s(&out("r.mcap")),
            ],
            vec!["reconstruct".into(), s(&rec), "--cameras".into(), s(&cams), "--out".into(), s(&out("r2.mcap"))],
            vec!["export".into(), s(&tracks), "--format".into(), "c3d".into(), "--out".into(), s(&out("e.c3d"))],
            vec!["export".into(), s(&tracks), "--format".into(), "bodies".into(), "--out".into(), s(&out("b.csv"))],
            vec![
                "export".into(),
                s(&tracks),
                "--format".into(),
                "csv".into(),
                "--fill-gaps".into(),
                "5".into(),
                "--out".into(),
                s(&out("f.csv")),
            ],
            vec!["label".into(), s(&tracks), "--markerset".into(), s(&set), "--out".into(), s(&out("l.mcap"))],
            vec!["label".into(), s(&tracks), "--markerset".into(), s(&bad_set), "--out".into(), s(&out("l2.mcap"))],
            vec!["markerset".into(), "create".into(), s(&c3d), "--out".into(), s(&out("m.json"))],
            vec!["calibrate".into(), s(&rec), "--method".into(), "wand".into(), "--out".into(), s(&out("c.json"))],
            vec!["convert".into(), s(&cams), "--to".into(), "anipose".into(), "--out".into(), s(&out("a.toml"))],
        ];
        for args in &commands {
            let o = Command::new(primas).args(args).output().unwrap();
            let code = o.status.code();
            let stderr = String::from_utf8_lossy(&o.stderr);
            assert!(code.is_some(), "{args:?} was killed by a signal");
            assert!(code != Some(101) && !stderr.contains("panicked"), "{args:?} panicked:\n{stderr}");
            if code != Some(0) {
                let error = stderr.lines().find(|l| l.starts_with("error:"));
                assert!(error.is_some(), "{args:?} failed without an error line:\n{stderr}");
            }
            checked += 1;
        }
    }
    eprintln!("hostile commands: {checked} runs on damaged files, no panic");
    let _ = std::fs::remove_dir_all(&dir);
}
