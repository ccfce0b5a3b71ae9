//! `uncertainty::Cov2`, the hand-written 2x2 algebra, against nalgebra (an independent
//! implementation) on random covariances: determinant, inverse, Mahalanobis distance,
//! Cholesky factor, eigenvalues and the major axis's direction.

use nalgebra::{Matrix2, Vector2};
use pedcast::uncertainty::Cov2;
use rand::{Rng, SeedableRng};

#[test]
fn cov2_agrees_with_nalgebra() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let close = |a: f64, b: f64, what: &str| assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{what}: {a} vs {b}");
    for _ in 0..10_000 {
        let (a, b, c) = (rng.random_range(0.05..3.0), rng.random_range(-2.0..2.0), rng.random_range(0.05..3.0));
        let cov = Cov2::new(a * a, a * b, b * b + c * c);
        let m = Matrix2::new(cov.xx, cov.xy, cov.xy, cov.yy);
        let d = [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)];
        let v = Vector2::new(d[0], d[1]);
        close(cov.det(), m.determinant(), "det");
        let (inv, minv) = (cov.inverse().unwrap(), m.try_inverse().unwrap());
        close(inv.xx, minv[(0, 0)], "inverse xx");
        close(inv.xy, minv[(0, 1)], "inverse xy");
        close(inv.yy, minv[(1, 1)], "inverse yy");
        close(cov.mahalanobis2(d), (v.transpose() * minv * v)[0], "Mahalanobis");
        let (l11, l21, l22) = cov.cholesky().unwrap();
        let l = m.cholesky().unwrap().l();
        close(l11, l[(0, 0)], "cholesky l11");
        close(l21, l[(1, 0)], "cholesky l21");
        close(l22, l[(1, 1)], "cholesky l22");
        let axes = cov.axes();
        let eig = m.symmetric_eigen();
        let (major, minor) = if eig.eigenvalues[0] >= eig.eigenvalues[1] { (0, 1) } else { (1, 0) };
        close(axes.var_major, eig.eigenvalues[major], "major variance");
        close(axes.var_minor, eig.eigenvalues[minor], "minor variance");
        // The major axis's direction, up to its sign.
        let u = eig.eigenvectors.column(major);
        let (s, co) = axes.angle_rad.sin_cos();
        assert!((co * u[1] - s * u[0]).abs() < 1e-6, "major axis direction of {cov:?}");
    }
}
