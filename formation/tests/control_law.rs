//! The control laws of one agent against hand-worked numbers: eq. 2-4 (proposed) and eq. 43
//! (Ren), one sample, one robot with one or two neighbours. The truth is the equation
//! evaluated by hand below each case, not the code.

use formation::experiment::{preset, ControllerKind, RenFile};
use formation::reference::MAX_DIMS;
use formation::sim::{control_law, AgentErrors, LaneGains, NeighbourState, Plan};
use formation::stability::Gains;

fn v(x: f64, y: f64) -> [f64; MAX_DIMS] {
    let mut a = [0.0; MAX_DIMS];
    a[0] = x;
    a[1] = y;
    a
}

fn own(e: [f64; MAX_DIMS], de: [f64; MAX_DIMS], vm: [f64; MAX_DIMS]) -> AgentErrors<f64> {
    AgentErrors {
        e,
        de,
        vm,
        cs: (1.0, 0.0),
    }
}

fn plan(controller: ControllerKind) -> Plan {
    let mut f = preset("set1").unwrap();
    f.controller = controller;
    f.ren = Some(RenFile {
        gamma0: Some(0.5),
        gamma1: Some(2.0),
        reference_gain: Some(1.0),
    });
    Plan::new(&f.validate().unwrap())
}

/// u_i = dzeta_iD - beta de_i - alpha e_i - sum_j a_ij (gamma (e_i - e_j) + delta (de_i - de_j))
#[test]
fn the_proposed_law_is_eq_3_plus_eq_4() {
    let p = plan(ControllerKind::Proposed);
    let g = Gains {
        alpha: 0.2,
        beta: 0.8,
        gamma: 0.3,
        delta: 0.6,
    };
    let (k, i) = (40, 1);
    let acc = p.desired[k * p.n + i].acc;
    let me = own(v(0.01, -0.02), v(0.003, 0.004), v(0.0, 0.0));
    let (e1, de1, z) = (v(-0.01, 0.0), v(0.001, -0.002), v(0.0, 0.0));
    let (e2, de2) = (v(0.02, 0.01), v(0.0, 0.0));
    let nb = [
        (
            1.0,
            NeighbourState {
                e: &e1,
                de: &de1,
                vm: &z,
                u_prev: &z,
            },
        ),
        (
            0.5,
            NeighbourState {
                e: &e2,
                de: &de2,
                vm: &z,
                u_prev: &z,
            },
        ),
    ];
    let u = control_law(&p, &LaneGains::of(&g), k, i, &me, nb.iter().copied());
    // x: -0.8*0.003 - 0.2*0.01 - [1.0*(0.3*0.02 + 0.6*0.002) + 0.5*(0.3*(-0.01) + 0.6*0.003)]
    let want_x = acc[0] - 0.0024 - 0.002 - (0.0072 + 0.5 * (-0.003 + 0.0018));
    // y: -0.8*0.004 - 0.2*(-0.02) - [1.0*(0.3*(-0.02) + 0.6*0.006) + 0.5*(0.3*(-0.03) + 0.6*0.004)]
    let want_y = acc[1] - 0.0032 + 0.004 - ((-0.006 + 0.0036) + 0.5 * (-0.009 + 0.0024));
    assert!((u[0] - want_x).abs() < 1e-15, "{} vs {want_x}", u[0]);
    assert!((u[1] - want_y).abs() < 1e-15, "{} vs {want_y}", u[1]);
}

/// Eq. 43 with g_ir = 1:
/// u_i = [sum_j a_ij (a_j - g0 (e_i - e_j) - g1 (v_i - v_j)) + g_ir (dv_r - g0 e_i - g1 (v_i -
/// v_r))] / (sum_j a_ij + g_ir), with a_j the neighbour's acceleration of the previous sample
/// and v_r, dv_r the centre's motion.
#[test]
fn rens_law_is_eq_43_with_the_previous_accelerations() {
    let p = plan(ControllerKind::Ren);
    let g = LaneGains::of(&Gains {
        alpha: 0.2,
        beta: 0.8,
        gamma: 0.3,
        delta: 0.6,
    });
    let (k, i) = (90, 2);
    let (dc, ddc) = p.centre_motion[k];
    let me = own(v(0.01, 0.02), v(0.0, 0.0), v(0.05, -0.01));
    let (e1, vm1, a1, z) = (v(-0.02, 0.01), v(0.04, 0.0), v(0.001, 0.002), v(0.0, 0.0));
    let nb = [(
        2.0,
        NeighbourState {
            e: &e1,
            de: &z,
            vm: &vm1,
            u_prev: &a1,
        },
    )];
    let u = control_law(&p, &g, k, i, &me, nb.iter().copied());
    let (g0, g1) = (0.5, 2.0);
    for d in 0..2 {
        let (ei, vi) = (me.e[d], me.vm[d]);
        let neighbour = 2.0 * (a1[d] - g0 * (ei - e1[d]) - g1 * (vi - vm1[d]));
        let reference = ddc[d] - g0 * ei - g1 * (vi - dc[d]);
        let want = (neighbour + reference) / 3.0;
        assert!((u[d] - want).abs() < 1e-15, "axis {d}: {} vs {want}", u[d]);
    }
    // the previous acceleration of the neighbour enters with weight a_ij / (k_i): change it
    // and u moves by exactly that
    let a1b = v(0.011, 0.002);
    let nb = [(
        2.0,
        NeighbourState {
            e: &e1,
            de: &z,
            vm: &vm1,
            u_prev: &a1b,
        },
    )];
    let u2 = control_law(&p, &g, k, i, &me, nb.iter().copied());
    assert!(((u2[0] - u[0]) - 2.0 * 0.01 / 3.0).abs() < 1e-15);
    assert_eq!(u2[1], u[1]);
}

/// Eq. 43's denominator sum_j a_ij + g_ir is 0 for an agent with g_ir = 0 that hears no
/// neighbour: nothing to follow, u = 0 (the choice the paper leaves open), finite.
#[test]
fn rens_law_with_no_reference_gain_and_no_neighbour_is_no_acceleration() {
    let mut f = preset("set1").unwrap();
    f.controller = ControllerKind::Ren;
    f.ren = Some(RenFile {
        gamma0: Some(0.5),
        gamma1: Some(2.0),
        reference_gain: Some(0.0),
    });
    let p = Plan::new(&f.validate().unwrap());
    let g = LaneGains::of(&Gains::PAPER);
    let me = own(v(0.01, 0.02), v(0.0, 0.0), v(0.05, -0.01));
    let u = control_law(&p, &g, 90, 2, &me, std::iter::empty());
    assert_eq!(u, [0.0; MAX_DIMS]);
}
