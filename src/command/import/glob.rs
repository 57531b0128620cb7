//! File names of an imported folder: natural order ([`natural_cmp`]) and shell-style patterns
//! ([`Glob`], the `glob` of [`ImportOptions`](super::ImportOptions)).

use std::cmp::Ordering;

use crate::error::{Error, Result};

/// Natural order of file names: runs of digits compare as numbers (`Image2` < `Image10`), the
/// rest byte-wise; names equal as numbers (`01` and `1`) fall back to byte order.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    loop {
        match (x.first(), y.first()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(c), Some(d)) if c.is_ascii_digit() && d.is_ascii_digit() => {
                let split = |s: &[u8]| s.iter().position(|b| !b.is_ascii_digit()).unwrap_or(s.len());
                let (nx, ny) = (split(x), split(y));
                let trim = |s: &[u8]| {
                    let z = s.iter().position(|&b| b != b'0').unwrap_or(s.len());
                    s[z..].to_vec()
                };
                let (tx, ty) = (trim(&x[..nx]), trim(&y[..ny]));
                let ord = tx.len().cmp(&ty.len()).then_with(|| tx.cmp(&ty));
                if ord != Ordering::Equal {
                    return ord;
                }
                x = &x[nx..];
                y = &y[ny..];
            }
            (Some(c), Some(d)) => {
                if c != d {
                    return c.cmp(d);
                }
                x = &x[1..];
                y = &y[1..];
            }
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Token {
    Literal(char),
    AnyChar,
    Star,
    Class { negated: bool, ranges: Vec<(char, char)> },
}

/// A shell-style file-name pattern: `*` any run of characters, `?` one character, `[abc]`,
/// `[a-z]`, `[!0-9]` (or `[^0-9]`) one character of a set, `\` escapes the next character.
/// Matching is case-sensitive and on the whole name; a name starting with `.` only matches a
/// pattern starting with `.` (as in the shell).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Glob {
    pattern: String,
    tokens: Vec<Token>,
}

impl Glob {
    /// Parse `pattern`; an empty pattern, a path (with `/`), an unclosed `[` or a reversed
    /// range is an error.
    pub fn new(pattern: &str) -> Result<Self> {
        let bad = |reason: &str| Error::BadGlob { pattern: pattern.to_string(), reason: reason.to_string() };
        if pattern.is_empty() {
            return Err(bad("the pattern is empty"));
        }
        if pattern.contains('/') || pattern.contains(std::path::MAIN_SEPARATOR) {
            return Err(bad("it matches file names inside FOLDER, not paths; put the directory in FOLDER"));
        }
        let mut tokens = Vec::new();
        let mut chars = pattern.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '*' => {
                    if tokens.last() != Some(&Token::Star) {
                        tokens.push(Token::Star);
                    }
                }
                '?' => tokens.push(Token::AnyChar),
                '\\' => tokens.push(Token::Literal(chars.next().ok_or_else(|| bad("it ends with a lone \\"))?)),
                '[' => {
                    let negated = matches!(chars.peek(), Some('!') | Some('^'));
                    if negated {
                        chars.next();
                    }
                    let mut ranges = Vec::new();
                    let mut first = true;
                    loop {
                        let c = chars.next().ok_or_else(|| bad("a [ is not closed by ]"))?;
                        if c == ']' && !first {
                            break;
                        }
                        first = false;
                        let lo =
                            if c == '\\' { chars.next().ok_or_else(|| bad("a [ is not closed by ]"))? } else { c };
                        let mut hi = lo;
                        if chars.peek() == Some(&'-') {
                            let mut ahead = chars.clone();
                            ahead.next();
                            if let Some(&h) = ahead.peek().filter(|&&h| h != ']') {
                                chars.next();
                                chars.next();
                                hi = h;
                            }
                        }
                        if hi < lo {
                            return Err(bad(&format!("the range {lo}-{hi} is reversed")));
                        }
                        ranges.push((lo, hi));
                    }
                    tokens.push(Token::Class { negated, ranges });
                }
                c => tokens.push(Token::Literal(c)),
            }
        }
        Ok(Glob { pattern: pattern.to_string(), tokens })
    }

    /// The pattern as given.
    pub fn as_str(&self) -> &str {
        &self.pattern
    }

    /// Whether a file name matches.
    pub fn matches(&self, name: &str) -> bool {
        let s: Vec<char> = name.chars().collect();
        if s.first() == Some(&'.') && self.tokens.first() != Some(&Token::Literal('.')) {
            return false;
        }
        let one = |t: &Token, c: char| match t {
            Token::Literal(l) => *l == c,
            Token::AnyChar => true,
            Token::Class { negated, ranges } => ranges.iter().any(|&(lo, hi)| lo <= c && c <= hi) != *negated,
            Token::Star => false,
        };
        // Two pointers with one backtrack point: the last star and where its run ends.
        let (mut p, mut i) = (0, 0);
        let mut star: Option<(usize, usize)> = None;
        while i < s.len() {
            if p < self.tokens.len() && self.tokens[p] == Token::Star {
                star = Some((p, i));
                p += 1;
            } else if p < self.tokens.len() && one(&self.tokens[p], s[i]) {
                p += 1;
                i += 1;
            } else if let Some((sp, si)) = star {
                p = sp + 1;
                i = si + 1;
                star = Some((sp, si + 1));
            } else {
                return false;
            }
        }
        self.tokens[p..].iter().all(|t| *t == Token::Star)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec!["Image10.jpg", "Image2.jpg", "Image1.jpg", "image0.jpg", "Image02.jpg", "a", "Image2b.jpg"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, vec!["Image1.jpg", "Image02.jpg", "Image2.jpg", "Image2b.jpg", "Image10.jpg", "a", "image0.jpg"]);
        assert_eq!(natural_cmp("images-00010.png", "images-00100.png"), Ordering::Less);
        assert_eq!(natural_cmp("x99999999999999999999999", "x100000000000000000000000"), Ordering::Less);
    }

    #[test]
    fn glob_patterns() {
        let g = |p: &str| Glob::new(p).unwrap();
        assert!(g("*.png").matches("a.png"));
        assert!(!g("*.png").matches(".png.png"));
        assert!(!g("*.png").matches("a.jpg"));
        assert!(!g("*.png").matches("a.png.txt"));
        assert!(g("*").matches("anything"));
        assert!(!g("*").matches(".hidden"));
        assert!(g(".*").matches(".hidden"));
        assert!(g("img?.jp*g").matches("img1.jpeg"));
        assert!(g("img?.jp*g").matches("img1.jpg"));
        assert!(!g("img?.jp*g").matches("img10.jpg"));
        assert!(g("[0-9]*.png").matches("0001.png"));
        assert!(!g("[!0-9]*.png").matches("0001.png"));
        assert!(g("[^0-9]*.png").matches("x1.png"));
        assert!(g("[]a]").matches("]"));
        assert!(g("a[-x]").matches("a-"));
        assert!(g(r"\*.png").matches("*.png"));
        assert!(!g(r"\*.png").matches("a.png"));
        assert!(g("*a*b*c").matches("xxaxxbxxbxc"));
        assert!(!g("*a*b*c").matches("xxaxxbxxbx"));
        assert!(Glob::new("[abc").is_err());
        assert!(Glob::new("dir/*.png").is_err());
        assert!(Glob::new("[z-a]").is_err());
        assert!(Glob::new("").is_err());
    }
}
