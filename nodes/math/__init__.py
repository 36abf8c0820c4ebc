"""Pure math of the AUV (no Zenoh, no wall clock, no global randomness).

model: Sirene 3-DOF dynamics (1)-(2); thrusters: allocation, saturation, lag; noise: sensor
noise models; observer: current observer (18)-(19); control: laws (20), (24), (26), (28), (34);
switching: way-point logic (30)-(32). Equation numbers are those of Aguiar & Pascoal.
"""
