//! What leaves Felis: the time-series vocabulary (`channels`), Rerun logging and its
//! blueprint (`rerun_log`, `blueprint`), tables (`table`) and provenance.
pub mod blueprint;
pub mod channels;
pub mod provenance;
pub mod rerun_log;
pub mod table;

use anyhow::{Context, Result};
use std::path::Path;

/// Write a file whole or not at all: `write` fills `.NAME.partial` beside `path`, which is
/// renamed to `path` once written and removed if writing fails, so that a full disk or an
/// interruption never leaves half a file under the name (nor replaces an older whole one).
pub fn write_whole(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let name = path
        .file_name()
        .with_context(|| format!("{}: no file name", path.display()))?;
    let tmp = path.with_file_name(format!(".{}.partial", name.to_string_lossy()));
    let done = write(&tmp).and_then(|()| Ok(std::fs::rename(&tmp, path)?));
    if done.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    done
}

/// The progress of runs in simulated seconds, on stderr (hidden if `hidden`, and by
/// indicatif when stderr is not a terminal): one bar for every command that runs
/// simulations for more than a few seconds (`run`, `record`, `sweep`, `report`).
pub fn simulated_seconds_bar(total_s: f64, hidden: bool) -> indicatif::ProgressBar {
    bar(
        total_s.ceil() as u64,
        hidden,
        "{bar:40} {pos}/{len} simulated s ({eta} left)",
    )
}

/// The progress of many tasks (runs, scan branches), named `what`, on stderr as
/// [`simulated_seconds_bar`]: `accept`, `robustness`, `bench --convergence`.
pub fn tasks_bar(what: &str, tasks: usize) -> indicatif::ProgressBar {
    let b = bar(
        tasks as u64,
        false,
        "{msg:>12} {bar:40} {pos}/{len} ({eta} left)",
    );
    b.set_message(what.to_string());
    b
}

fn bar(len: u64, hidden: bool, template: &str) -> indicatif::ProgressBar {
    let bar = if hidden {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(len)
    };
    bar.set_style(indicatif::ProgressStyle::with_template(template).expect("valid template"));
    bar
}

/// One run's whole simulated seconds, counted into a bar that may be shared by runs in
/// parallel.
pub struct Seconds<'a> {
    bar: &'a indicatif::ProgressBar,
    counted: u64,
}

impl<'a> Seconds<'a> {
    pub fn of(bar: &'a indicatif::ProgressBar) -> Self {
        Seconds { bar, counted: 0 }
    }

    /// After a step at simulated time `t` (s).
    pub fn tick(&mut self, t: f64) {
        let whole = t as u64;
        if whole > self.counted {
            self.bar.inc(whole - self.counted);
            self.counted = whole;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A write that fails half-way leaves neither half a file under the name nor its
    /// temporary, and an older whole file stays; one that succeeds leaves only the file.
    #[test]
    fn a_file_is_written_whole_or_not_at_all() {
        let dir = std::env::temp_dir().join(format!("felis-whole-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trace.csv");
        let half = |tmp: &Path| -> Result<()> {
            std::fs::write(tmp, "t,step\n0,")?;
            anyhow::bail!("No space left on device")
        };
        assert!(write_whole(&path, half).is_err());
        let names = || -> Vec<String> {
            let mut v: Vec<String> = std::fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        };
        assert!(names().is_empty(), "{:?}", names());
        write_whole(&path, |tmp| Ok(std::fs::write(tmp, "t,step\n0,0\n")?)).unwrap();
        assert!(write_whole(&path, half).is_err());
        assert_eq!(names(), ["trace.csv"]);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "t,step\n0,0\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
