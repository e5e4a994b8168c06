//! Independent parser check: PlayCanvas `splat-transform` reads the PLY (SH 0..3), SPZ (v2, v3,
//! v4) and `.splat` files we write and must find the same Gaussian count, SH bands and values.
//! It decodes SPZ without axis conversion, so its SPZ positions are in RUB: `(x, -y, -z)` of
//! ours, which also checks our RDF↔RUB convention against another implementation.

mod common;

use std::path::Path;
use std::process::Command;

use splatbake::formats::{self, spz, WriteOptions};
use splatbake::gaussians::Cloud;

fn cloud(n: usize, degree: u8) -> Cloud {
    common::synthetic_cloud(n, degree, common::distinct_sh)
}

/// Runs splat-transform `input → csv`; returns (column names, rows).
fn read_with_splat_transform(tool: &Path, input: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let csv = input.with_extension("csv");
    let out = Command::new(tool).arg("-w").arg(input).arg(&csv).output().expect("run splat-transform");
    assert!(
        out.status.success(),
        "splat-transform failed on {}:\n{}\n{}",
        input.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(|s| s.to_string()).collect();
    let rows = lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect()).collect();
    (names, rows)
}

fn bands(names: &[String]) -> usize {
    match names.iter().filter(|n| n.starts_with("f_rest_")).count() {
        0 => 0,
        9 => 1,
        24 => 2,
        45 => 3,
        n => panic!("{n} f_rest columns"),
    }
}

fn column(names: &[String], rows: &[Vec<f64>], name: &str) -> Vec<f64> {
    let k = names.iter().position(|n| n == name).unwrap_or_else(|| panic!("no column {name} in {names:?}"));
    rows.iter().map(|r| r[k]).collect()
}

#[test]
fn splat_transform_reads_what_we_write() {
    let Some(tool) = common::splat_transform() else { return };
    let dir = tempfile::tempdir().unwrap();
    let n = 300;
    let mut checked = Vec::new();
    for degree in 0..=3u8 {
        let c = cloud(n, degree);
        let mut targets: Vec<(String, u32)> = vec![(format!("sh{degree}.ply"), 0), (format!("sh{degree}_v3.spz"), 3)];
        if degree == 2 {
            targets.push((format!("sh{degree}_v2.spz"), 2));
            targets.push((format!("sh{degree}_v4.spz"), 4));
        }
        if degree == 0 {
            targets.push(("sh0.splat".into(), 0));
        }
        for (name, version) in targets {
            let path = dir.path().join(&name);
            let opts = WriteOptions {
                spz: spz::SpzWriteOptions { version: version.max(2), ..Default::default() },
                ..Default::default()
            };
            formats::write_cloud_with(&path, &c, &opts).unwrap();
            let (names, rows) = read_with_splat_transform(&tool, &path);
            assert_eq!(rows.len(), n, "{name}: count");
            assert_eq!(bands(&names), if name.ends_with(".splat") { 0 } else { degree as usize }, "{name}: SH bands");
            let (x, y, z) = (column(&names, &rows, "x"), column(&names, &rows, "y"), column(&names, &rows, "z"));
            let is_spz = name.ends_with(".spz");
            let tol = if is_spz { 1.0 / 4096.0 } else { 1e-6 };
            for i in 0..n {
                let p = c.positions[i];
                // SPZ: splat-transform keeps the file's RUB axes.
                let want = if is_spz { [p[0], -p[1], -p[2]] } else { p };
                assert!((x[i] - want[0] as f64).abs() <= tol, "{name} x[{i}]");
                assert!((y[i] - want[1] as f64).abs() <= tol, "{name} y[{i}]: {} vs {}", y[i], want[1]);
                assert!((z[i] - want[2] as f64).abs() <= tol, "{name} z[{i}]");
            }
            if name.ends_with(".ply") {
                // PLY values are exact: logit opacity and log-scale as we wrote them.
                let op = column(&names, &rows, "opacity");
                for i in 0..n {
                    assert!((op[i] - formats::deactivate_opacity(c.opacities[i]) as f64).abs() < 1e-5);
                }
            }
            checked.push(name);
        }
    }
    assert_eq!(checked.len(), 11, "{checked:?}");
}
