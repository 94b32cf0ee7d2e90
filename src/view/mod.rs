//! The view: a web page that shows a formation — live while `quadform fly --view` flies it (or `quadform sim --view` simulates it), or
//! replayed from a .tlog or an output folder by `quadform view` (docs/view.md).
//!
//! - [`model`]: what is shown, as plain data (a scene, and a frame per moment), pure;
//! - [`fleet`]: the simulator's own vehicles (`quadform sim --view`) turned into those frames, pure;
//! - [`replay`]: a .tlog or a `simulate`/`fly` output folder turned into those frames, pure;
//! - [`server`]: the thin shell that serves the page (built into the binary) and the frames.
//!
//! The split is the project's usual one: everything that decides what the user sees is data in
//! and data out, tested without a socket; the server only moves it, and can never reach a
//! vehicle.

pub mod fleet;
pub mod model;
pub mod replay;
pub mod server;
