//! `trajectory.csv`: one row per vehicle per sample.
//!
//! Header (exactly): `t,id,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,thrust,ref_x,ref_y,ref_z`.
//! t in s; id the MAVLink system id; position and velocity NED in m and m/s; the attitude
//! quaternion body FRD → NED; body rates in rad/s; collective thrust in N; ref the position
//! the vehicle was tracking, m.

use std::fmt::Write as _;
use std::io::Write;

use crate::lockstep::Sample;

/// The header line, without the newline.
pub const HEADER: &str = "t,id,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,thrust,ref_x,ref_y,ref_z";

/// Write `samples` as trajectory.csv to `out`.
pub fn write(out: &mut dyn Write, samples: &[Sample]) -> std::io::Result<()> {
    let mut buf = String::with_capacity(64 + samples.len() * 200);
    buf.push_str(HEADER);
    buf.push('\n');
    for s in samples {
        let st = &s.state;
        let q = st.attitude;
        let (p, v, w, r) = (st.position_m, st.velocity_mps, st.body_rate_radps, s.reference_m);
        // Writing to a String cannot fail.
        let _ = writeln!(
            buf,
            "{:.4},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.7},{:.7},{:.7},{:.7},{:.6},{:.6},{:.6},{:.5},{:.6},{:.6},{:.6}",
            s.t_s, s.index + 1, p.x, p.y, p.z, v.x, v.y, v.z, q.w, q.i, q.j, q.k, w.x, w.y, w.z, s.thrust_n, r.x, r.y, r.z
        );
    }
    out.write_all(buf.as_bytes())
}
