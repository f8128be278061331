//! What the tools read besides their flags' plain values: the lines of stdin, for the tools
//! that read one JSON object per line (`apf eval`, and `kin` without its value flag) — on
//! a terminal they say what they wait for, and stdin without a single object is bad input
//! rather than a silent success — and whole-number flags that name their range.

use std::io::{BufRead, IsTerminal};

use anyhow::{Context, Result};

use crate::exit::{fail, BAD_INPUT};

/// Calls `each(source, line)` for every non-blank line of stdin, `source` naming it
/// (`stdin line 3`). `what` names one line's object (`scene`) and `alternative` the flag
/// that replaces stdin, if any (`--q Q1,...,QN`). On a terminal, first tells on stderr what
/// it reads; fails with [`BAD_INPUT`] when stdin ends without a non-blank line.
pub(crate) fn each_stdin_line(
    what: &str,
    alternative: Option<&str>,
    mut each: impl FnMut(&str, &str) -> Result<()>,
) -> Result<()> {
    let stdin = std::io::stdin();
    let or_flag = alternative.map_or_else(String::new, |flag| format!(" (or pass {flag})"));
    if stdin.is_terminal() {
        eprintln!("dapf: reading one JSON {what} per line from stdin{or_flag}; Ctrl-D ends");
    }
    let mut seen = false;
    for (n, line) in stdin.lock().lines().enumerate() {
        let line = line.context("reading stdin")?;
        if line.trim().is_empty() {
            continue;
        }
        seen = true;
        each(&format!("stdin line {}", n + 1), &line)?;
    }
    if seen {
        Ok(())
    } else {
        Err(fail(
            BAD_INPUT,
            format!("stdin held no {what}: give one JSON {what} per line{or_flag}"),
        ))
    }
}

/// A clap value parser of a whole number in `[min, max]` whose error names that range, for
/// a negative number too (clap's own says "invalid digit").
pub(crate) fn whole(min: u64, max: u64) -> impl Fn(&str) -> Result<u64, String> + Clone {
    move |text| {
        text.trim()
            .parse::<i128>()
            .ok()
            .and_then(|v| u64::try_from(v).ok())
            .filter(|v| (min..=max).contains(v))
            .ok_or_else(|| format!("must be a whole number in [{min}, {max}]"))
    }
}
