//! Analytic scenes with known sharp edges and borders, sampled uniformly or by
//! a simulated terrestrial scanner; the project's own test-input generator.
