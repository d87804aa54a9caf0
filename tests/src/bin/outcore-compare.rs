//! `outcore-compare REF.exr IMAGE.exr...`: relMSE (raw and corrected for the reference's
//! noise, using REF_var.exr when present) and per-channel mean ratio of each image.

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: outcore-compare REF.exr IMAGE.exr...");
        return std::process::ExitCode::from(2);
    }
    let load = |p: &str| outcore_tests::compare::read_exr(std::path::Path::new(p));
    let run = || -> Result<(), String> {
        let r = load(&args[0])?;
        let var_path = args[0].trim_end_matches(".exr").to_owned() + "_var.exr";
        let var = std::path::Path::new(&var_path)
            .exists()
            .then(|| load(&var_path))
            .transpose()?;
        println!(
            "{:<40} {:>10} {:>12} {:>24}",
            "image", "relMSE", "relMSE_corr", "mean/ref - 1 (R G B)"
        );
        for p in &args[1..] {
            let x = load(p)?;
            let m = outcore_tests::compare::compare(&x, &r, var.as_ref())?;
            let differ = x
                .data
                .iter()
                .zip(&r.data)
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            let e = m.mean_ratio_error;
            println!(
                "{p:<40} {:>10.6} {:>12.6} {:>+8.4} {:>+8.4} {:>+8.4}  {differ} values differ in bits",
                m.rel_mse, m.rel_mse_corrected, e[0], e[1], e[2]
            );
        }
        Ok(())
    };
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
