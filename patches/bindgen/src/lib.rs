//! Nothing: see this crate's Cargo.toml. iceoryx2-pal-posix's build script
//! uses bindgen only when built for QNX, which this project is not.
