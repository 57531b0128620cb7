//! The per-image CSVs of an import: log times (`times`) and scene attributes (`attributes`),
//! one row per selected image in natural file order.

use std::path::Path;

use crate::error::{Error, Result};
use crate::setting::Setting;

/// The fields of a CSV line: split at `,`, `;` or tab when it has one, else at whitespace.
fn fields(line: &str) -> Vec<&str> {
    if line.contains([',', ';', '\t']) {
        line.split([',', ';', '\t']).map(str::trim).collect()
    } else {
        line.split_whitespace().collect()
    }
}

/// The non-empty, non-comment lines of a CSV, with their 1-based line numbers.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(k, l)| (k + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

/// Decimal seconds (`1403636579.763555`, `12`, `0.5`) to nanoseconds, exactly (digits beyond
/// the ninth decimal are dropped). `None` for anything else (signs, exponents, empty).
pub fn parse_seconds(s: &str) -> Option<u64> {
    let s = s.trim();
    let (int, frac) = s.split_once('.').unwrap_or((s, ""));
    if (int.is_empty() && frac.is_empty()) || !int.bytes().chain(frac.bytes()).all(|b| b.is_ascii_digit()) {
        return None;
    }
    let secs: u64 = if int.is_empty() { 0 } else { int.parse().ok()? };
    let nanos = frac.bytes().take(9).enumerate().map(|(i, b)| (b - b'0') as u64 * 10u64.pow(8 - i as u32)).sum::<u64>();
    secs.checked_mul(1_000_000_000)?.checked_add(nanos)
}

/// The text of a CSV (a regular file).
fn read_text(path: &Path) -> Result<String> {
    crate::input::check_regular_file(path)?;
    std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })
}

/// `--times`: one time in seconds per selected image (first field of each row), strictly
/// increasing; a first line whose first field does not parse as a number is a header. A
/// number that is not a non-negative decimal (`-1`, `1e9`) is refused, on the first line too:
/// log times count nanoseconds from the Unix epoch and cannot be negative.
pub(super) fn read_times(path: &Path, n_images: usize) -> Result<Vec<u64>> {
    let err = |reason: String| Error::ImportCsv { setting: Setting::Times, path: path.to_path_buf(), reason };
    let text = read_text(path)?;
    let mut times: Vec<u64> = Vec::new();
    for (k, (line_no, line)) in data_lines(&text).enumerate() {
        let first = fields(line).first().copied().unwrap_or("");
        let Some(t) = parse_seconds(first) else {
            let number = first.parse::<f64>().ok();
            if k == 0 && number.is_none() {
                continue; // header
            }
            if number.is_some_and(|v| v < 0.0) {
                return Err(err(format!(
                    "line {line_no}: time {first} is negative; log times count from the Unix epoch and cannot be \
                     before it (shift every time by the same offset)"
                )));
            }
            return Err(err(format!(
                "line {line_no}: {first:?} is not a time in seconds (a non-negative decimal number such as 1403636579.763555)"
            )));
        };
        if let Some(&prev) = times.last() {
            if t <= prev {
                return Err(err(format!(
                    "line {line_no}: time {first} is not after the previous one; times must increase strictly"
                )));
            }
        }
        times.push(t);
    }
    if times.len() != n_images {
        return Err(err(format!(
            "has {} times but {n_images} images are selected (one time per image, in natural file order, before {})",
            times.len(),
            crate::msg![Setting::Every].worded()
        )));
    }
    Ok(times)
}

/// The rows of an attribute CSV and the names from its header.
pub(super) struct AttributeTable {
    pub(super) labels: Option<Vec<String>>,
    pub(super) rows: Vec<Vec<f64>>,
}

/// `--attributes`: rows of D numbers in [0, 1], one per selected image; a first line with a
/// field that is not a number is a header holding the D attribute names.
pub(super) fn read_attribute_csv(path: &Path, n_images: usize) -> Result<AttributeTable> {
    let err =
        |reason: String| Error::ImportCsv { setting: Setting::ImportAttributes, path: path.to_path_buf(), reason };
    let text = read_text(path)?;
    let mut labels: Option<Vec<String>> = None;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (k, (line_no, line)) in data_lines(&text).enumerate() {
        let f = fields(line);
        let parsed: Option<Vec<f64>> = f.iter().map(|x| x.parse::<f64>().ok()).collect();
        let Some(row) = parsed else {
            if k == 0 {
                let names: Vec<String> = f.iter().map(|s| s.trim_matches('"').to_string()).collect();
                if names.iter().any(String::is_empty) {
                    return Err(err(format!("line {line_no}: the header has an empty attribute name")));
                }
                labels = Some(names);
                continue;
            }
            let bad = f.iter().find(|x| x.parse::<f64>().is_err()).copied().unwrap_or("");
            return Err(err(format!("line {line_no}: {bad:?} is not a number")));
        };
        if let Some((j, v)) = row.iter().enumerate().find(|(_, v)| !(v.is_finite() && (0.0..=1.0).contains(*v))) {
            return Err(err(format!(
                "line {line_no}: value {} ({v}) is not a probability in [0, 1] (schema semseq.SceneAttributes)",
                j + 1
            )));
        }
        let expected = labels.as_ref().map(Vec::len).or(rows.first().map(Vec::len));
        if let Some(d) = expected.filter(|&d| d != row.len()) {
            return Err(err(format!("line {line_no}: {} values, expected {d} like the first line", row.len())));
        }
        rows.push(row);
    }
    if rows.len() != n_images {
        return Err(err(format!(
            "has {} rows of attributes but {n_images} images are selected (one row per image, in natural file order, before {})",
            rows.len(),
            crate::msg![Setting::Every].worded()
        )));
    }
    Ok(AttributeTable { labels, rows })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds() {
        assert_eq!(parse_seconds("12"), Some(12_000_000_000));
        assert_eq!(parse_seconds("0.5"), Some(500_000_000));
        assert_eq!(parse_seconds(".25"), Some(250_000_000));
        assert_eq!(parse_seconds("1403636579.763555"), Some(1_403_636_579_763_555_000));
        assert_eq!(parse_seconds("1.0000000019"), Some(1_000_000_001));
        for bad in ["", ".", "-1", "1e9", "abc", "1.2.3", "+1"] {
            assert_eq!(parse_seconds(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn csv_fields() {
        assert_eq!(fields("a, b ,c"), vec!["a", "b", "c"]);
        assert_eq!(fields("0.1  0.2"), vec!["0.1", "0.2"]);
        assert_eq!(fields("1;2"), vec!["1", "2"]);
    }
}
