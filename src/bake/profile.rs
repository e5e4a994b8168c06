//! `bake --profile`: where a bake's time went, one row a stage, largest first, with the share
//! of the whole run and what no stage accounts for.

use std::collections::BTreeMap;

/// The table `bake --profile` prints: each stage's seconds and share of `total_s`, largest
/// first, then the unaccounted rest and the total.
pub fn table(stages: &BTreeMap<String, f64>, total_s: f64) -> String {
    let mut rows: Vec<(&str, f64)> = stages.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    rows.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(b.0)));
    let share = |s: f64| if total_s > 0.0 { 100.0 * s / total_s } else { 0.0 };
    let mut t = format!("{:<18} {:>10} {:>7}\n", "stage", "wall s", "share");
    for (name, s) in &rows {
        t.push_str(&format!("{name:<18} {s:>10.3} {:>6.1}%\n", share(*s)));
    }
    let other = total_s - rows.iter().map(|r| r.1).sum::<f64>();
    t.push_str(&format!("{:<18} {other:>10.3} {:>6.1}%\n", "(other)", share(other)));
    t.push_str(&format!("{:<18} {total_s:>10.3} {:>6.1}%\n", "total", 100.0));
    t
}

#[cfg(test)]
mod tests {
    #[test]
    fn rows_are_sorted_and_the_rest_is_shown() {
        let stages = [("load".to_string(), 1.0), ("simulate".to_string(), 6.0), ("cache.ply".to_string(), 2.0)];
        let t = super::table(&stages.into_iter().collect(), 10.0);
        let names: Vec<&str> = t.lines().map(|l| l.split_whitespace().next().unwrap_or("")).collect();
        assert_eq!(names, ["stage", "simulate", "cache.ply", "load", "(other)", "total"]);
        assert!(t.contains("60.0%") && t.lines().nth(4).is_some_and(|l| l.contains("1.000")), "{t}");
    }
}
