//! Who teaches, and how they err: the TAMER credit window that turns timed
//! signals into rewards ([`credit`]), the judge's verdict on a step
//! ([`teacher`]), simulated people with their faults and the
//! [`person::Person`] seam ([`person`]), the loop that holds each signal
//! until its time comes ([`watching`]), and what a person wants
//! ([`profiles`]).

pub mod profiles;
pub mod credit;
pub mod teacher;
pub mod person;
pub mod watching;
