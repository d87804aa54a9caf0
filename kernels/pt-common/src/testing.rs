//! Statistics shared by the sampling tests (test builds only).

/// Upper critical value of chi-square with `dof` degrees of freedom at a significance of
/// about 1e-4 (Wilson-Hilferty approximation).
pub fn chi2_critical(dof: f64) -> f64 {
    let z = 3.72;
    let a = 2.0 / (9.0 * dof);
    dof * (1.0 - a + z * a.sqrt()).powi(3)
}

/// The chi-square statistic of observed against expected counts over the bins whose
/// expectation is at least 5, and its degrees of freedom.
pub fn chi2(observed: &[f64], expected: &[f64]) -> (f64, f64) {
    let (mut c, mut bins) = (0.0, 0usize);
    for (o, e) in observed.iter().zip(expected) {
        if *e >= 5.0 {
            c += (o - e) * (o - e) / e;
            bins += 1;
        }
    }
    (c, bins.saturating_sub(1) as f64)
}
