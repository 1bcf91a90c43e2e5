//! Joint positions in CSV: [`read_csv`].

use std::collections::BTreeSet;
use std::io::BufRead;

use crate::bag::match_names;
use crate::recording::{finish, MissingVelocity, Samples};
use crate::{Error, ImportParams, JointOrder, Recording};

/// Reads `t,q1,...,qn` rows under a header line. Positions only: velocities are
/// differentiated.
///
/// The header's first column is `t` (seconds); the others name the joints. Generic names
/// `q1,...,qn` mean the columns are the joints in order (with [`JointOrder::Names`] their
/// number must match); other names are matched to the joint order, columns not in it are
/// ignored. Blank lines and lines starting with `#` are skipped. `t` must increase from row to
/// row and is kept as written.
///
/// # Errors
/// [`Error::Csv`] naming the line (and column) of a malformed row, [`Error::TimeNotIncreasing`]
/// naming the line, [`Error::MissingJoints`] for the header, [`Error::Empty`] for a file
/// without rows, and the gap and velocity errors of [`read_mcap`](crate::read_mcap).
pub fn read_csv<R: BufRead>(input: R, params: &ImportParams) -> Result<Recording, Error> {
    params.check()?;
    let mut lines = input.lines().enumerate().map(|(i, line)| (i + 1, line));
    let mut header = None;
    for (number, line) in lines.by_ref() {
        let line = line?;
        if !skip(&line) {
            header = Some((number, line));
            break;
        }
    }
    let Some((header_line, header)) = header else {
        return Err(Error::Empty { what: "the CSV file has no header line".into() });
    };
    // Spreadsheet exports often start with a UTF-8 byte order mark.
    let header = header.trim_start_matches('\u{feff}');
    let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
    if columns[0] != "t" {
        return Err(Error::Csv {
            line: header_line,
            problem: format!("the first column is {:?}, not t", columns[0]),
        });
    }
    let found = &columns[1..];
    if found.is_empty() {
        return Err(Error::Csv { line: header_line, problem: "no joint columns after t".into() });
    }
    let generic = found.iter().enumerate().all(|(i, c)| *c == format!("q{}", i + 1));
    let mut ignored = BTreeSet::new();
    let (joint_names, picks) = match &params.joints {
        JointOrder::AsRecorded => (found.to_vec(), (0..found.len()).collect()),
        JointOrder::Names(names) if generic => {
            if names.len() != found.len() {
                return Err(Error::Csv {
                    line: header_line,
                    problem: format!(
                        "{} columns q1..q{} for {} joints {names:?}",
                        found.len(),
                        found.len(),
                        names.len()
                    ),
                });
            }
            (names.clone(), (0..found.len()).collect())
        }
        JointOrder::Names(names) => {
            let picks = match_names(found, names, "the CSV header", &mut ignored)?;
            (names.clone(), picks)
        }
    };
    let dof = joint_names.len();
    let mut t = Vec::new();
    let mut positions = Vec::new();
    let mut row = vec![0.0; found.len()];
    for (line, text) in lines {
        let text = text?;
        if skip(&text) {
            continue;
        }
        let mut fields = text.split(',');
        let time = number(fields.next().unwrap_or(""), line, "t")?;
        for (c, value) in row.iter_mut().enumerate() {
            let field = fields.next().ok_or_else(|| Error::Csv {
                line,
                problem: format!("{} columns, the header has {}", c + 1, columns.len()),
            })?;
            *value = number(field, line, &found[c])?;
        }
        if fields.next().is_some() {
            return Err(Error::Csv {
                line,
                problem: format!("more than the header's {} columns", columns.len()),
            });
        }
        if let Some(&previous) = t.last() {
            if time <= previous {
                return Err(Error::TimeNotIncreasing { line, t: time, previous });
            }
        }
        t.push(time);
        positions.extend(picks.iter().map(|&c: &usize| row[c]));
    }
    if t.is_empty() {
        return Err(Error::Empty { what: "the CSV file has a header but no rows".into() });
    }
    let velocities = vec![0.0; t.len() * dof];
    let samples = Samples {
        t,
        joint_names,
        positions,
        velocities,
        missing: MissingVelocity::Csv,
        start_ns: None,
        ignored_joints: ignored.into_iter().collect(),
    };
    finish(samples, params)
}

fn skip(line: &str) -> bool {
    let line = line.trim();
    line.is_empty() || line.starts_with('#')
}

fn number(field: &str, line: usize, column: &str) -> Result<f64, Error> {
    let field = field.trim();
    match field.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(value) => {
            Err(Error::NonFinite { at: format!("line {line}"), what: column.to_string(), value })
        }
        Err(_) => {
            Err(Error::Csv { line, problem: format!("column {column}: {field:?} is not a number") })
        }
    }
}
