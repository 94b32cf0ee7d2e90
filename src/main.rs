fn main() {
    let m = quadform::mission::Mission::load(std::path::Path::new(&std::env::args().nth(1).unwrap())).unwrap();
    let t = std::time::Instant::now();
    let r = quadform::lockstep::run(&m, Default::default(), &mut |_| {});
    let s = quadform::record::summary::Summary::new(&m, &r, t.elapsed().as_secs_f64());
    if std::env::var("DBG").is_ok() { for m in r.ticks.iter().step_by(250) { println!("{:.3} err {:.5} lead {:.5}", m.t_s, m.formation_error_m, m.centroid_to_leader_m); } for s in &r.final_states { println!("{:?} {:?} {:?} eul {:?}", s.position_m.as_slice(), s.velocity_mps.as_slice(), s.body_rate_radps.as_slice(), s.attitude.euler_angles()); } return; }
    println!("{}", serde_json::to_string_pretty(&s).unwrap());
}
#[allow(dead_code)]
fn dbg() {}
