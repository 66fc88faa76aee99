//! Dryden turbulence, low-altitude form of MIL-F-8785C §3.7.2 (also MIL-HDBK-1797
//! §4.9.3, and the Aerospace Blockset's "Dryden Wind Turbulence Model"), with its
//! shaping filters discretised exactly.
//!
//! Intensities and scale lengths (h in feet, 10 ft ≤ h ≤ 1000 ft; W₂₀ the wind speed
//! 20 ft above the ground):
//!
//! ```text
//! σ_w = 0.1 W₂₀,    σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4
//! L_w = h,          L_u = L_v = h / (0.177 + 0.000823 h)^1.2
//! ```
//!
//! Spectra along the flight path (Taylor's frozen field advected at speed V, one-sided,
//! ω in rad/s, ∫₀^∞ Φ dω = σ²):
//!
//! ```text
//! Φ_u(ω) = σ_u² (2 L_u / (π V)) / (1 + (L_u ω / V)²)
//! Φ_v(ω) = σ_v² (L_v / (π V)) (1 + 3 (L_v ω / V)²) / (1 + (L_v ω / V)²)²     (w: L_w, σ_w)
//! ```
//!
//! i.e. the shaping filters H_u(s) = σ_u √(2 L_u / (π V)) / (1 + (L_u/V) s) and
//! H_v(s) = σ_v √(L_v / (π V)) (1 + √3 (L_v/V) s) / (1 + (L_v/V) s)², whose
//! autocorrelations are R_u(τ) = σ_u² e^{−Vτ/L_u} and
//! R_v(τ) = σ_v² (1 − Vτ / (2 L_v)) e^{−Vτ/L_v}.
//!
//! Exact discretisation (the sampled sequence has exactly these autocorrelations at
//! the sample lags, for any Δt): with λ = V/L and h = λΔt, the u filter is the
//! Gauss-Markov process x ← e^{−h} x + σ √(1 − e^{−2h}) n; the v and w filters are the
//! cascade z₁' = −λ z₁ + λ n, z₂' = λ (z₁ − z₂) (so z₂ = λ²/(s+λ)² n) with output
//! y = σ/√λ (√3 z₁ + (1 − √3) z₂), which is H_v. Its transition is
//! Φ = e^{−h} [[1, 0], [h, 1]] and its stationary covariance (unit white noise)
//! P = λ [[1/2, 1/4], [1/4, 1/4]] (so Var y = σ²); the discrete driving noise has the
//! covariance Q = P − Φ P Φᵀ (stationarity), drawn through its Cholesky factor.
//!
//! The standard's form is for flight at an airspeed V well above the turbulence
//! intensity. A hovering quadrotor has no airspeed of its own: V is the speed at which
//! the turbulent field is carried past it (the mean wind, or the drone's own speed),
//! a parameter of [`super::wind`] (as it is an input of the Aerospace Blockset's
//! block). Below 10 ft the scale lengths of 10 ft are used (the standard's lower
//! bound; indoors the flights were at 1-3 m). MIL-HDBK-1797's v and w spectra are
//! written with 2 L_v and 2 L_w and half the scale; this file follows MIL-F-8785C.

use super::gauss;

/// Feet per metre conversion of the standard's formulas.
const FT: f64 = 0.3048;

/// Intensities (m/s, same unit as W₂₀) and scale lengths (m) of the low-altitude form.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowAltitude {
    pub sigma_u: f64,
    pub sigma_v: f64,
    pub sigma_w: f64,
    pub l_u: f64,
    pub l_v: f64,
    pub l_w: f64,
}

impl LowAltitude {
    /// The standard's intensities and scales at height `h_m` (m) for a wind of
    /// `w20` (m/s) 20 ft above the ground. `h_m` is clamped to [10 ft, 1000 ft].
    pub fn new(h_m: f64, w20: f64) -> Self {
        let h = (h_m / FT).clamp(10.0, 1000.0);
        let d = 0.177 + 0.000823 * h;
        let sigma_w = 0.1 * w20;
        let sigma_u = sigma_w / libm::pow(d, 0.4);
        let l_u = h / libm::pow(d, 1.2) * FT;
        Self {
            sigma_u,
            sigma_v: sigma_u,
            sigma_w,
            l_u,
            l_v: l_u,
            l_w: h * FT,
        }
    }
}

/// The first-order (longitudinal, u) Dryden filter, exactly discretised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FirstOrder {
    phi: f64,
    gain: f64,
    pub x: f64,
}

impl FirstOrder {
    /// σ (m/s), scale L (m), advection speed V (m/s), sample period Δt (s).
    pub fn new(sigma: f64, l: f64, v: f64, dt: f64) -> Self {
        let h = v / l * dt;
        Self {
            phi: libm::exp(-h),
            gain: sigma * (-libm::expm1(-2.0 * h)).sqrt(),
            x: 0.0,
        }
    }

    /// A first value drawn from the stationary distribution (no start-up transient).
    pub fn start(&mut self, sigma: f64, rng: &mut impl rand::Rng) {
        self.x = sigma * gauss(rng);
    }

    pub fn step(&mut self, rng: &mut impl rand::Rng) -> f64 {
        self.x = self.phi * self.x + self.gain * gauss(rng);
        self.x
    }
}

/// The second-order (lateral v and vertical w) Dryden filter, exactly discretised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondOrder {
    /// e^{−h}
    a: f64,
    /// h = λΔt
    h: f64,
    /// Cholesky factor of Q (lower: l11, l21, l22), for the normalised state.
    l11: f64,
    l21: f64,
    l22: f64,
    /// Output gain σ (the state is normalised so that Var(√3 z₁ + (1−√3) z₂) = 1).
    sigma: f64,
    pub z: [f64; 2],
}

/// Stationary covariance of the normalised state (P / λ of the module doc).
const P: [[f64; 2]; 2] = [[0.5, 0.25], [0.25, 0.25]];
const SQRT3: f64 = 1.732_050_807_568_877_2;

impl SecondOrder {
    pub fn new(sigma: f64, l: f64, v: f64, dt: f64) -> Self {
        let h = v / l * dt;
        let a = libm::exp(-h);
        let one_minus_a2 = -libm::expm1(-2.0 * h);
        let a2 = a * a;
        let (p11, p12, p22) = (P[0][0], P[0][1], P[1][1]);
        let q11 = p11 * one_minus_a2;
        let q12 = p12 * one_minus_a2 - a2 * h * p11;
        let q22 = p22 * one_minus_a2 - a2 * (h * h * p11 + 2.0 * h * p12);
        let l11 = q11.max(0.0).sqrt();
        let l21 = if l11 > 0.0 { q12 / l11 } else { 0.0 };
        let l22 = (q22 - l21 * l21).max(0.0).sqrt();
        Self {
            a,
            h,
            l11,
            l21,
            l22,
            sigma,
            z: [0.0; 2],
        }
    }

    /// A first state drawn from the stationary distribution P.
    pub fn start(&mut self, rng: &mut impl rand::Rng) {
        // Cholesky of P: [[√½, 0], [¼/√½, √(¼ − ⅛)]]
        let c11 = P[0][0].sqrt();
        let c21 = P[0][1] / c11;
        let c22 = (P[1][1] - c21 * c21).sqrt();
        let (n1, n2) = (gauss(rng), gauss(rng));
        self.z = [c11 * n1, c21 * n1 + c22 * n2];
    }

    pub fn step(&mut self, rng: &mut impl rand::Rng) -> f64 {
        let (n1, n2) = (gauss(rng), gauss(rng));
        let [z1, z2] = self.z;
        self.z = [
            self.a * z1 + self.l11 * n1,
            self.a * (self.h * z1 + z2) + self.l21 * n1 + self.l22 * n2,
        ];
        self.output()
    }

    pub fn output(&self) -> f64 {
        self.sigma * (SQRT3 * self.z[0] + (1.0 - SQRT3) * self.z[1])
    }
}

/// The three components (u along the mean wind, v across it, w vertical), m/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dryden {
    pub scales: LowAltitude,
    pub u: FirstOrder,
    pub v: SecondOrder,
    pub w: SecondOrder,
}

impl Dryden {
    /// The low-altitude model at height `h_m` (m) with W₂₀ = `w20` (m/s), advected at
    /// `speed` (m/s, > 0), sampled every `dt` seconds.
    pub fn new(h_m: f64, w20: f64, speed: f64, dt: f64) -> Self {
        Self::with_scales(LowAltitude::new(h_m, w20), speed, dt)
    }

    pub fn with_scales(s: LowAltitude, speed: f64, dt: f64) -> Self {
        Self {
            scales: s,
            u: FirstOrder::new(s.sigma_u, s.l_u, speed, dt),
            v: SecondOrder::new(s.sigma_v, s.l_v, speed, dt),
            w: SecondOrder::new(s.sigma_w, s.l_w, speed, dt),
        }
    }

    /// Draws the first state from the stationary distribution.
    pub fn start(&mut self, rng: &mut impl rand::Rng) {
        self.u.start(self.scales.sigma_u, rng);
        self.v.start(rng);
        self.w.start(rng);
    }

    /// One sample (u, v, w), m/s.
    pub fn step(&mut self, rng: &mut impl rand::Rng) -> [f64; 3] {
        let u = self.u.step(rng);
        let v = self.v.step(rng);
        let w = self.w.step(rng);
        [u, v, w]
    }
}

/// The standard's one-sided spectra (m²/s² per rad/s) at ω (rad/s): first order (u).
pub fn spectrum_u(sigma: f64, l: f64, v: f64, omega: f64) -> f64 {
    let x = l * omega / v;
    sigma * sigma * 2.0 * l / (std::f64::consts::PI * v) / (1.0 + x * x)
}

/// The standard's one-sided spectrum of v and w (second order).
pub fn spectrum_vw(sigma: f64, l: f64, v: f64, omega: f64) -> f64 {
    let x = l * omega / v;
    sigma * sigma * l / (std::f64::consts::PI * v) * (1.0 + 3.0 * x * x)
        / ((1.0 + x * x) * (1.0 + x * x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn low_altitude_scales_follow_the_standard() {
        // h = 100 ft: d = 0.2593, σ_u/σ_w = d^-0.4, L_u = 100 / d^1.2 ft
        let s = LowAltitude::new(100.0 * FT, 10.0);
        let d: f64 = 0.177 + 0.0823;
        assert!((s.sigma_w - 1.0).abs() < 1e-12);
        assert!(
            (s.sigma_u - libm::pow(d, -0.4)).abs() < 1e-12,
            "{}",
            s.sigma_u
        );
        assert!(
            (s.l_u / FT - 100.0 / libm::pow(d, 1.2)).abs() < 1e-9,
            "{}",
            s.l_u
        );
        assert!((s.l_w - 100.0 * FT).abs() < 1e-12);
        // below 10 ft the scales of 10 ft
        assert_eq!(
            LowAltitude::new(1.0, 10.0),
            LowAltitude::new(10.0 * FT, 10.0)
        );
    }

    #[test]
    fn spectra_integrate_to_the_variance() {
        // trapezoid on ω = V/L tan(θ) over θ in (0, π/2): ∫ Φ dω = σ²
        for f in [spectrum_u, spectrum_vw] {
            let (sigma, l, v) = (0.7, 3.0, 2.0);
            let n = 200_000;
            let mut sum = 0.0;
            for k in 0..n {
                let th = (k as f64 + 0.5) / n as f64 * std::f64::consts::FRAC_PI_2;
                let w = v / l * libm::tan(th);
                let dw = v / l / (libm::cos(th) * libm::cos(th)) * std::f64::consts::FRAC_PI_2
                    / n as f64;
                sum += f(sigma, l, v, w) * dw;
            }
            assert!((sum / (sigma * sigma) - 1.0).abs() < 1e-6, "{sum}");
        }
    }

    /// Sample autocorrelation at lag k over a long run.
    fn autocorr(x: &[f64], k: usize) -> f64 {
        let n = x.len() - k;
        (0..n).map(|i| x[i] * x[i + k]).sum::<f64>() / n as f64
    }

    #[test]
    fn filters_have_the_standard_autocorrelation() {
        let (sigma, l, v, dt) = (1.0, 2.0, 4.0, 0.02);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut u = FirstOrder::new(sigma, l, v, dt);
        let mut w = SecondOrder::new(sigma, l, v, dt);
        u.start(sigma, &mut rng);
        w.start(&mut rng);
        let n = 2_000_000;
        let (mut xs, mut ys) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for _ in 0..n {
            xs.push(u.step(&mut rng));
            ys.push(w.step(&mut rng));
        }
        // λ = 2 /s: the correlation time is 0.5 s = 25 samples; 2e6 samples are
        // 40 000 correlation times, a standard error of about 1 % on the variance
        for k in [0usize, 10, 25, 50, 100] {
            let tau = k as f64 * dt;
            let ru = sigma * sigma * libm::exp(-v * tau / l);
            let rw = sigma * sigma * (1.0 - v * tau / (2.0 * l)) * libm::exp(-v * tau / l);
            let (eu, ew) = (autocorr(&xs, k), autocorr(&ys, k));
            assert!((eu - ru).abs() < 0.03, "u lag {k}: {eu} vs {ru}");
            assert!((ew - rw).abs() < 0.03, "w lag {k}: {ew} vs {rw}");
        }
    }

    #[test]
    fn filters_have_the_standard_spectrum() {
        // averaged periodograms of 4096-sample segments against Φ(ω):
        // Φ̂(ω) = Δt |Σ x_k e^{−iωkΔt}|² / (N π) (one-sided, per rad/s)
        let (sigma, l, v, dt) = (1.0, 1.0, 5.0, 0.01);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut u = FirstOrder::new(sigma, l, v, dt);
        let mut w = SecondOrder::new(sigma, l, v, dt);
        u.start(sigma, &mut rng);
        w.start(&mut rng);
        let seg = 4096;
        let segs = 300;
        let omegas = [1.0, 5.0, 15.0];
        let mut pu = [0.0; 3];
        let mut pw = [0.0; 3];
        let mut xu = vec![0.0; seg];
        let mut xw = vec![0.0; seg];
        for _ in 0..segs {
            for k in 0..seg {
                xu[k] = u.step(&mut rng);
                xw[k] = w.step(&mut rng);
            }
            for (j, om) in omegas.iter().enumerate() {
                for (x, p) in [(&xu, &mut pu[j]), (&xw, &mut pw[j])] {
                    let (mut re, mut im) = (0.0, 0.0);
                    for (k, xk) in x.iter().enumerate() {
                        let ph = om * k as f64 * dt;
                        re += xk * libm::cos(ph);
                        im -= xk * libm::sin(ph);
                    }
                    *p += dt * (re * re + im * im) / (seg as f64 * std::f64::consts::PI);
                }
            }
        }
        for (j, om) in omegas.iter().enumerate() {
            let (eu, ew) = (pu[j] / segs as f64, pw[j] / segs as f64);
            let (tu, tw) = (spectrum_u(sigma, l, v, *om), spectrum_vw(sigma, l, v, *om));
            // 300 averaged periodograms: a standard error of 6 %; sampling at 100 Hz
            // (Nyquist 314 rad/s) aliases less than 1 % at these frequencies
            assert!((eu / tu - 1.0).abs() < 0.2, "u at {om}: {eu} vs {tu}");
            assert!((ew / tw - 1.0).abs() < 0.2, "w at {om}: {ew} vs {tw}");
        }
    }

    #[test]
    fn exact_discretisation_does_not_depend_on_the_step() {
        // one step of 2Δt has the transition and covariance of two steps of Δt
        let (sigma, l, v) = (1.0, 3.0, 2.0);
        let a = SecondOrder::new(sigma, l, v, 0.001);
        let b = SecondOrder::new(sigma, l, v, 0.002);
        // transition: e^{-2h} [[1,0],[2h,1]] = Φ(h)²
        assert!((b.a - a.a * a.a).abs() < 1e-15);
        assert!((b.h - 2.0 * a.h).abs() < 1e-15);
        // Q(2h) = Φ Q(h) Φᵀ + Q(h)
        let q = |s: &SecondOrder| [s.l11 * s.l11, s.l11 * s.l21, s.l21 * s.l21 + s.l22 * s.l22];
        let [q11, q12, q22] = q(&a);
        let (e, h) = (a.a, a.h);
        let f = [[e, 0.0], [e * h, e]];
        let fq = [
            [f[0][0] * q11, f[0][0] * q12],
            [f[1][0] * q11 + f[1][1] * q12, f[1][0] * q12 + f[1][1] * q22],
        ];
        let two = [
            fq[0][0] * f[0][0] + q11,
            fq[0][0] * f[1][0] + fq[0][1] * f[1][1] + q12,
            fq[1][0] * f[1][0] + fq[1][1] * f[1][1] + q22,
        ];
        let got = q(&b);
        for i in 0..3 {
            assert!(
                (got[i] - two[i]).abs() < 1e-12,
                "{i}: {} vs {}",
                got[i],
                two[i]
            );
        }
    }
}
