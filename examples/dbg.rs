use quadform::lockstep::*;
fn main() {
    let m = quadform::mission::Mission::load(std::path::Path::new(&std::env::args().nth(1).unwrap())).unwrap();
    let mut vehicles = vehicles_for(&m);
    let mut c = controller_for(&m);
    let dt = m.physics_dt_s;
    for tick in 0..9500 {
        let t = tick as f64 * 0.001;
        let states: Vec<_> = vehicles.iter().map(|v| v.state).collect();
        let cmds = c.tick(&states, &m.trajectory.sample(t), 0.0).to_vec();
        for (v, cmd) in vehicles.iter_mut().zip(&cmds) { v.command(cmd.setpoint); v.step(dt); }
        if tick % std::env::var("EVERY").ok().and_then(|v| v.parse().ok()).unwrap_or(500usize) == 0 || tick == 9499 {
            let vi: usize = std::env::var("VI").ok().and_then(|v| v.parse().ok()).unwrap_or(0); let v = &vehicles[vi];
            let e = v.attitude_error;
            println!("t {:.3} z3 {:.3?} z4 {:.3?} wd {:.2?} acc {:.2?} lim {} tau {:.1?} w {:.2?} tilt {:.1}", t, e.z3.as_slice(), e.z4.as_slice(), cmds[vi].setpoint.body_rate_radps.as_slice(), cmds[vi].accel_cmd_mps2.as_slice(), cmds[vi].limited, v.wrench.torque_nm.as_slice(), v.state.body_rate_radps.as_slice(), quadform_sim::frame::tilt_rad(&v.state.attitude).to_degrees());
        }
    }
}
