use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;

use anyhow::{bail, Context, Result};

use splatbake::report::progress::ProgressMode;
use splatbake::sim::models::nacc;

/// Project trial (p, q) states with the solver's own NACC return map, one CSV row each.
#[derive(clap::Args)]
#[command(after_help = "Input rows: p_tr,q_tr,p0,beta,M,k (k may be `inf` for the centre map; a header line \
                  starting with a letter is skipped). Output: p,q,case with case elastic|tip_right|tip_left|interior.\n\n\
                  Examples:\n  splatbake yield-map trials.csv\n  echo '900,5000,1000,0.6,2.36,2' | splatbake yield-map\n  \
                  echo '900,5000,1000,0.6,2.36,2' | splatbake yield-map --closest-point")]
pub struct Args {
    /// CSV file of trial states; standard input when absent.
    pub input: Option<PathBuf>,
    /// Use Appendix B.2's closest-point (normal) return instead of the pseudo-centre map (k is ignored).
    #[arg(long)]
    pub closest_point: bool,
}

pub fn run(args: Args, _progress: ProgressMode) -> Result<()> {
    let (reader, name): (Box<dyn BufRead>, String) = match &args.input {
        Some(p) => (
            Box::new(BufReader::new(std::fs::File::open(p).with_context(|| format!("{}: cannot open", p.display()))?)),
            p.display().to_string(),
        ),
        None => (Box::new(BufReader::new(std::io::stdin())), "<stdin>".into()),
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    writeln!(out, "p,q,case")?;
    for (i, line) in reader.lines().enumerate() {
        let line = line.with_context(|| format!("{name}: read error at line {}", i + 1))?;
        let t = line.trim();
        if t.is_empty() || (i == 0 && t.starts_with(|c: char| c.is_ascii_alphabetic())) {
            continue;
        }
        let fields: Vec<&str> = t.split(',').map(str::trim).collect();
        if fields.len() != 6 {
            bail!("{name}:{}: expected 6 fields p_tr,q_tr,p0,beta,M,k, got {}", i + 1, fields.len());
        }
        const NAMES: [&str; 6] = ["p_tr", "q_tr", "p0", "beta", "M", "k"];
        let mut v = [0.0f64; 6];
        for (j, f) in fields.iter().enumerate() {
            v[j] = f
                .parse::<f64>()
                .ok()
                .filter(|x| !x.is_nan() && (x.is_finite() || j == 5))
                .with_context(|| format!("{name}:{}: field `{}`: not a number: `{f}`", i + 1, NAMES[j]))?;
        }
        let [p_tr, q_tr, p0, beta, m, k] = v;
        if q_tr < 0.0 || p0 < 0.0 || beta < 0.0 || m <= 0.0 || k <= 0.0 {
            bail!("{name}:{}: need q_tr ≥ 0, p0 ≥ 0, beta ≥ 0, M > 0, k > 0", i + 1);
        }
        let (p, q, case) = if args.closest_point {
            nacc::project_closest_point(p_tr, q_tr, p0, beta, m)
        } else {
            nacc::project(p_tr, q_tr, p0, beta, m, k)
        };
        writeln!(out, "{p:.17e},{q:.17e},{}", case.as_str())?;
    }
    out.flush()?;
    Ok(())
}
