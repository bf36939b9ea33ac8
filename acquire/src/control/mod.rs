//! The daemon's side of the control socket: the server that serves `truthcart
//! start|stop|status` and the peer check that decides who may. The protocol, the status
//! schema and the client are the contract's ([`contract::control`]).

pub mod peer;
pub mod server;
