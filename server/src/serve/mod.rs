//! The live server: the simulation thread (`live`), the HTTP/JSON API (`api`) and the
//! dashboard's files (`web`). Nothing else imports it but `main` and the benches.
pub mod api;
pub mod live;
pub mod server;
pub mod web;
