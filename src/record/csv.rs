//! `trajectory.csv`: one row per vehicle per sample.
//!
//! Header (exactly): `t,id,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,thrust,ref_x,ref_y,ref_z`.
//! t in s; id the MAVLink system id; position and velocity NED in m and m/s; the attitude
//! quaternion body FRD → NED; body rates in rad/s; collective thrust in N; ref the position
//! the vehicle was tracking, m.
//!
//! A mission on more than one MAVLink network (docs/missions.md, "Networks") names each
//! vehicle by its mission id and its address: `t,id,network,system_id,x,…` (the header
//! [`HEADER_NETWORKS`]), id the mission's id, network from 0, system_id that network's
//! MAVLink system id. A mission that fits one network keeps the header above, byte for byte.

use std::fmt::Write as _;
use std::io::Write;

use crate::lockstep::Sample;
use crate::mission::MissionVehicle;

/// The header line, without the newline.
pub const HEADER: &str = "t,id,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,thrust,ref_x,ref_y,ref_z";

/// The header of a mission on several networks, without the newline.
pub const HEADER_NETWORKS: &str = "t,id,network,system_id,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,thrust,ref_x,ref_y,ref_z";

/// Write `samples` of the mission's `vehicles` (by index) as trajectory.csv to `out`, in
/// pieces (a 10,000-vehicle run's file is tens of MB).
pub fn write(out: &mut dyn Write, samples: &[Sample], vehicles: &[MissionVehicle]) -> std::io::Result<()> {
    let networks = vehicles.iter().any(|v| v.network != 0);
    let mut buf = String::with_capacity(1 << 20);
    buf.push_str(if networks { HEADER_NETWORKS } else { HEADER });
    buf.push('\n');
    for s in samples {
        let st = &s.state;
        let q = st.attitude;
        let (p, v, w, r) = (st.position_m, st.velocity_mps, st.body_rate_radps, s.reference_m);
        // Writing to a String cannot fail.
        let _ = write!(buf, "{:.4},", s.t_s);
        match vehicles.get(s.index).filter(|_| networks) {
            Some(mv) => {
                let _ = write!(buf, "{},{},{}", mv.id, mv.network, mv.system_id);
            }
            None => {
                let _ = write!(buf, "{}", s.index + 1);
            }
        }
        let _ = writeln!(
            buf,
            ",{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.7},{:.7},{:.7},{:.7},{:.6},{:.6},{:.6},{:.5},{:.6},{:.6},{:.6}",
            p.x, p.y, p.z, v.x, v.y, v.z, q.w, q.i, q.j, q.k, w.x, w.y, w.z, s.thrust_n, r.x, r.y, r.z
        );
        if buf.len() >= 1 << 20 {
            out.write_all(buf.as_bytes())?;
            buf.clear();
        }
    }
    out.write_all(buf.as_bytes())
}
