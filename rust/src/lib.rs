#![doc = include_str!("../README.md")]
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

// The heap and threads exist only behind the `std` feature, for the modules
// that need them (sweeps, the fixed-rate clock). The kernels below never
// name `std` or `alloc`; `cargo build --no-default-features` proves it.
#[cfg(feature = "std")]
extern crate std;

pub mod adc;
pub mod biquad;
pub mod cascade;
#[cfg(feature = "std")]
pub mod clock;
pub mod error;
pub mod limit;
#[cfg(feature = "std")]
pub mod linear;
pub mod metrics;
pub mod linalg;
pub mod noise;
pub mod options;
pub mod pid;
pub mod plant;
pub mod process;
pub mod pmac_axis;
pub mod quadrature;
pub mod supervisor;
#[cfg(feature = "std")]
pub mod sweep;
pub mod trajectory;

pub use adc::{AdcSample, AdcScale};
pub use biquad::{BandType, Biquad, Df2tState};
pub use error::{ConfigError, Error, ErrorKind, Requirement};
pub use limit::{LimitOutput, Limiter, LimiterConfig, LimiterState};
pub use options::Named;
pub use process::Process;
pub use pid::{AntiWindup, DerivativeFilter, DerivativeOn, Discretization, Pid, PidConfig, PidOutput, PidState};
pub use quadrature::{
    CounterExtender, CounterState, Decoding, EncoderScale, IndexMode, QuadratureConfig, QuadratureDecoder,
    QuadratureState,
};
