//! What the floor lets each wheel do: a wheel whose rim changes speed faster than friction can
//! accelerate the ground contact slips, and the motion it then reports is not the robot's.
//!
//! Friction bounds the force at a contact, so the contact's speed along the wheel's driven axis
//! can change by at most μ·g per second (the body's mass is shared among the wheels as their
//! load). Each wheel keeps the speed the ground can have reached; the difference from its rim
//! speed is slip. Slip in a hard reversal keeps one sign while the body catches up, so its
//! displacement adds coherently: the variance a wheel gains is that of the whole displacement
//! since the slip began, not of each step alone. Only the covariance follows: the floor's
//! friction is known roughly, and the mean stays the wheels'.

/// Standard gravity, m/s².
const GRAVITY_M_S2: f64 = 9.81;

/// One wheel's ground contact.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Contact {
    /// The speed the ground contact can have reached, m/s along the driven axis.
    ground_m_s: f64,
    /// The slip's displacement since it began, m.
    slipped_m: f64,
}

/// The wheels' contacts under a floor of friction `friction`.
#[derive(Debug, Clone, PartialEq)]
pub struct Traction {
    friction: f64,
    contacts: Vec<Option<Contact>>,
}

impl Traction {
    /// Contacts of `wheels` wheels on a floor of friction coefficient `friction` (no limit when
    /// it is not positive and finite).
    pub fn new(wheels: usize, friction: f64) -> Self {
        Self { friction, contacts: vec![None; wheels] }
    }

    /// A step of `dt_s` in which wheel `i` rolled at `rim_m_s[i]` (its speed along its driven
    /// axis, `None` when it is not measured). Returns each wheel's variance of rim speed over the
    /// step that slip adds, (m/s)²: what makes the slipped displacement's variance that of the
    /// whole slip so far.
    pub fn step(&mut self, rim_m_s: &[Option<f64>], dt_s: f64) -> Vec<f64> {
        let limit = self.friction * GRAVITY_M_S2 * dt_s;
        let usable = limit.is_finite() && limit > 0.0 && dt_s > 0.0;
        self.contacts
            .iter_mut()
            .zip(rim_m_s.iter().copied().chain(std::iter::repeat(None)))
            .map(|(contact, rim)| {
                let (Some(rim), true) = (rim.filter(|r| r.is_finite()), usable) else {
                    *contact = None;
                    return 0.0;
                };
                let Some(c) = contact.as_mut() else {
                    *contact = Some(Contact { ground_m_s: rim, slipped_m: 0.0 });
                    return 0.0;
                };
                c.ground_m_s += (rim - c.ground_m_s).clamp(-limit, limit);
                let slip = rim - c.ground_m_s;
                if slip == 0.0 {
                    c.slipped_m = 0.0;
                    return 0.0;
                }
                let before = c.slipped_m;
                c.slipped_m += slip.abs() * dt_s;
                (c.slipped_m * c.slipped_m - before * before) / (dt_s * dt_s)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps of 20 ms through `rims` (one rim speed per step for a single wheel); the summed
    /// displacement variance, m².
    fn slipped_variance(traction: &mut Traction, rims: &[f64]) -> f64 {
        rims.iter().map(|&r| traction.step(&[Some(r)], 0.02)[0] * 0.02 * 0.02).sum()
    }

    #[test]
    fn driving_within_the_floors_grip_adds_nothing() {
        // 0.3 m/s reached over half a second: 0.6 m/s², far inside μg = 3.4 m/s².
        let mut traction = Traction::new(1, 0.35);
        let rims: Vec<f64> = (0..40).map(|k| (0.3 * k as f64 / 25.0).min(0.3)).collect();
        assert_eq!(slipped_variance(&mut traction, &rims), 0.0);
    }

    #[test]
    fn a_reversal_faster_than_the_grip_claims_the_whole_slip() {
        // +0.3 to −0.3 m/s in one 20 ms step on μ = 0.35: the ground follows at 3.43 m/s², so it
        // needs 175 ms; the rim's lead over the ground adds up to about 0.6 × 0.175 / 2 (47 mm
        // in steps of 20 ms).
        let mut traction = Traction::new(1, 0.35);
        let mut rims = vec![0.3; 5];
        rims.extend(std::iter::repeat_n(-0.3, 20));
        let variance = slipped_variance(&mut traction, &rims);
        let sigma = variance.sqrt();
        assert!((sigma - 0.0466).abs() < 0.001, "{sigma}");
        // Counted step by step as independent, the same slip would claim 19 mm.
        let mut ground: f64 = 0.3;
        let independent: f64 = rims
            .iter()
            .map(|&r| {
                ground += (r - ground).clamp(-0.0686, 0.0686);
                ((r - ground) * 0.02).powi(2)
            })
            .sum::<f64>()
            .sqrt();
        assert!(independent < sigma / 2.0, "{independent} {sigma}");
    }

    #[test]
    fn a_slip_that_ended_starts_afresh() {
        let mut traction = Traction::new(1, 0.35);
        let mut rims = vec![0.0, 0.3];
        rims.extend(std::iter::repeat_n(0.3, 10));
        let first = slipped_variance(&mut traction, &rims);
        let second = slipped_variance(&mut traction, &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(first > 0.0 && second > 0.0);
        // Each event claims its own slip (both 10.3 mm: 0.3 m/s made up at 3.43 m/s²), not their sum.
        assert!((first.sqrt() - 0.0103).abs() < 0.0005, "{}", first.sqrt());
        assert!((second.sqrt() - 0.0103).abs() < 0.0005, "{}", second.sqrt());
    }

    #[test]
    fn an_unmeasured_wheel_adds_nothing_and_starts_again_where_it_is_seen() {
        let mut traction = Traction::new(2, 0.35);
        assert_eq!(traction.step(&[Some(0.0), None], 0.02), vec![0.0, 0.0]);
        // Wheel 1 first seen at 0.3 m/s: no history, no slip.
        assert_eq!(traction.step(&[Some(0.0), Some(0.3)], 0.02), vec![0.0, 0.0]);
        let no_limit = Traction::new(1, f64::NAN).step(&[Some(1.0)], 0.02);
        assert_eq!(no_limit, vec![0.0]);
    }
}
