//! The natural order of file names, the one order views and frames are listed in: runs of digits
//! compare as numbers (`2.jpg` before `10.jpg`), everything else as case-insensitive text. Owns
//! that comparison and the stable sorts built on it (pure).

use std::cmp::Ordering;
use std::iter::Peekable;
use std::path::PathBuf;
use std::str::Chars;

/// `a` against `b` in natural order. Names that differ only in case or in leading zeros
/// (`A.png`, `a.png`; `02.png`, `2.png`) are equal: a stable sort keeps them as they came.
pub fn compare(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.chars().peekable(), b.chars().peekable());
    loop {
        let (c, d) = match (x.peek(), y.peek()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(&c), Some(&d)) => (c, d),
        };
        let order = if c.is_ascii_digit() && d.is_ascii_digit() {
            compare_numbers(&digit_run(&mut x), &digit_run(&mut y))
        } else {
            x.next();
            y.next();
            c.to_lowercase().cmp(d.to_lowercase())
        };
        if order != Ordering::Equal {
            return order;
        }
    }
}

fn digit_run(chars: &mut Peekable<Chars<'_>>) -> String {
    let mut run = String::new();
    while let Some(c) = chars.next_if(char::is_ascii_digit) {
        run.push(c);
    }
    run
}

/// Two runs of ASCII digits by their value, however long (no overflow).
fn compare_numbers(a: &str, b: &str) -> Ordering {
    let (a, b) = (a.trim_start_matches('0'), b.trim_start_matches('0'));
    a.len().cmp(&b.len()).then_with(|| a.cmp(b))
}

/// Sorts `items` by the natural order of their names; equal names keep their order.
pub fn sort_by_name<T>(items: &mut [T], name: impl Fn(&T) -> &str) {
    items.sort_by(|a, b| compare(name(a), name(b)));
}

/// Sorts paths by the natural order of their file names, then byte order (a folder's listing
/// comes in no particular order, so ties must not depend on it).
pub fn sort_paths(paths: &mut [PathBuf]) {
    paths.sort_by(|a, b| {
        let name = |p: &PathBuf| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        compare(&name(a), &name(b)).then_with(|| a.cmp(b))
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sorted(names: &[&str]) -> Vec<String> {
        let mut v: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        sort_by_name(&mut v, |s| s);
        v
    }

    #[test]
    fn digit_runs_compare_as_numbers() {
        assert_eq!(
            sorted(&["10.png", "2.png", "1.png", "20.png", "3.png"]),
            ["1.png", "2.png", "3.png", "10.png", "20.png"]
        );
        assert_eq!(
            sorted(&["calibration10.jpg", "calibration9.jpg", "calibration1.jpg"]),
            ["calibration1.jpg", "calibration9.jpg", "calibration10.jpg"]
        );
        // Several runs, each by its value.
        assert_eq!(
            sorted(&["cam2_view10.png", "cam10_view1.png", "cam2_view9.png"]),
            ["cam2_view9.png", "cam2_view10.png", "cam10_view1.png"]
        );
        // Longer than any integer type.
        assert_eq!(
            compare(
                "123456789012345678901234567890",
                "99999999999999999999999999999"
            ),
            Ordering::Greater
        );
    }

    #[test]
    fn text_is_case_insensitive_and_a_prefix_comes_first() {
        assert_eq!(
            sorted(&["b.png", "A.png", "a2.png", "a10.png", "B1.png"]),
            ["A.png", "a2.png", "a10.png", "b.png", "B1.png"]
        );
        assert_eq!(
            sorted(&["Left10", "left9", "LEFT"]),
            ["LEFT", "left9", "Left10"]
        );
        assert_eq!(compare("view", "view1"), Ordering::Less);
        assert_eq!(compare("", ""), Ordering::Equal);
        assert_eq!(compare("Ärger", "ärger"), Ordering::Equal);
        // Digits before letters, as in plain text.
        assert_eq!(compare("1.png", "a.png"), Ordering::Less);
    }

    #[test]
    fn ties_keep_the_order_they_came_in() {
        let mut v = vec![("a.png", 0), ("02.png", 1), ("A.png", 2), ("2.png", 3)];
        sort_by_name(&mut v, |(n, _)| n);
        assert_eq!(v, [("02.png", 1), ("2.png", 3), ("a.png", 0), ("A.png", 2)]);
        assert_eq!(compare("02.png", "2.png"), Ordering::Equal);
    }

    #[test]
    fn paths_sort_by_file_name_then_bytes() {
        let mut v: Vec<PathBuf> = ["/d/b.png", "/d/10.png", "/d/B.png", "/d/2.png"]
            .iter()
            .map(PathBuf::from)
            .collect();
        sort_paths(&mut v);
        let names: Vec<&str> = v.iter().map(|p| p.to_str().unwrap()).collect();
        assert_eq!(names, ["/d/2.png", "/d/10.png", "/d/B.png", "/d/b.png"]);
    }
}
