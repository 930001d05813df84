//! Properties of the four drives: forward(inverse(twist)) == twist for every twist the drive
//! can make, and for the 4-wheel drives inverse(forward(w)) is the orthogonal projection onto
//! consistent wheel speeds.

use proptest::prelude::*;
use swarm_robot::kinematics::{BodyTwist, Drive, DriveKind};

fn drives() -> Vec<Drive> {
    vec![
        Drive::omni4_x(0.03, 0.12).expect("valid"),
        Drive::omni3(0.029, 0.1).expect("valid"),
        Drive::mecanum(0.04, 0.15, 0.12).expect("valid"),
        Drive::differential(0.05, 0.18).expect("valid"),
    ]
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

proptest! {
    #[test]
    fn forward_inverts_inverse_for_every_makeable_twist(vx in -2.0f64..2.0, vy in -2.0f64..2.0, omega in -10.0f64..10.0) {
        for drive in drives() {
            let vy = if drive.kind() == DriveKind::Differential { 0.0 } else { vy };
            let twist = BodyTwist::new(vx, vy, omega);
            prop_assert!(drive.can_make(&twist));
            let back = drive.forward(&drive.inverse(&twist)).expect("wheel count").twist;
            prop_assert!(close(back.vx_m_s, vx) && close(back.vy_m_s, vy) && close(back.omega_rad_s, omega),
                "{:?}: {:?} -> {:?}", drive.kind(), twist, back);
            let solution = drive.forward(&drive.inverse(&twist)).expect("wheel count");
            prop_assert!(solution.residual_rad_s.iter().all(|r| r.abs() < 1e-9), "consistent wheels leave no residual");
        }
    }

    #[test]
    fn inverse_of_forward_is_the_projection_onto_consistent_speeds(w in prop::array::uniform4(-50.0f64..50.0)) {
        for drive in drives().into_iter().filter(|d| d.wheel_count() == 4) {
            let projected = drive.project(&w).expect("4 wheels");
            // A projection: applying it twice changes nothing…
            let twice = drive.project(&projected).expect("4 wheels");
            for (a, b) in projected.iter().zip(&twice) {
                prop_assert!(close(*a, *b));
            }
            // …and what it removes (the residual) is orthogonal to every consistent speed set.
            let residual: Vec<f64> = w.iter().zip(&projected).map(|(a, b)| a - b).collect();
            for basis in [BodyTwist::new(1.0, 0.0, 0.0), BodyTwist::new(0.0, 1.0, 0.0), BodyTwist::new(0.0, 0.0, 1.0)] {
                let column = drive.inverse(&basis);
                let dot: f64 = column.iter().zip(&residual).map(|(c, r)| c * r).sum();
                prop_assert!(dot.abs() < 1e-6, "{:?}: residual not orthogonal ({dot})", drive.kind());
            }
            prop_assert_eq!(drive.residual_dof(), 1);
        }
    }

    #[test]
    fn three_wheel_omni_reproduces_any_wheel_speeds(w in prop::array::uniform3(-50.0f64..50.0)) {
        let drive = Drive::omni3(0.029, 0.1).expect("valid");
        let projected = drive.project(&w).expect("3 wheels");
        for (a, b) in w.iter().zip(&projected) {
            prop_assert!(close(*a, *b), "three wheels, three degrees of freedom: every set is consistent");
        }
    }
}

#[test]
fn a_differential_base_cannot_move_sideways() {
    let drive = Drive::differential(0.05, 0.18).expect("valid");
    assert!(!drive.can_make(&BodyTwist::new(0.0, 0.1, 0.0)));
    let twist = drive.forward(&drive.inverse(&BodyTwist::new(0.2, 0.3, 0.5))).expect("2 wheels").twist;
    assert!(twist.vy_m_s.abs() < 1e-12, "the sideways part is lost: {twist:?}");
}
