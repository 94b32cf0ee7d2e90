use nalgebra::*;
use quadform_sim::*;
fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let a = Airframe::paper();
    let mut p = Profile::realistic(&a, 2.5);
    p.torque_max_nm = Vector3::new(args[0], args[0], args[1]);
    p.body_rate_max_radps = Vector3::repeat(args[2].to_radians());
    p.motor_time_constant_s = args[3];
    let mut v = Vehicle::new(a, p, AttitudeGains { k3: 100.0, k4: 30.0 }, RigidBodyState::at_rest(Vector3::new(0.0,0.0,-10.0)), None);
    let mut sp = AttitudeSetpoint::level(a.weight_n());
    sp.attitude = UnitQuaternion::from_euler_angles(args[4].to_radians(), args[5].to_radians(), 0.0);
    v.command(sp);
    for k in 0..2000 { v.step(0.001); if k % 50 == 0 { let (r,pi,y) = v.state.attitude.euler_angles(); println!("{:.3} eul {:.1} {:.1} {:.1} w {:.2?} tau {:.2?} V {:.3}", k as f64*0.001, r.to_degrees(), pi.to_degrees(), y.to_degrees(), v.state.body_rate_radps.as_slice(), v.wrench.torque_nm.as_slice(), v.attitude_error.lyapunov); } }
}
