//! vmsoft facade
