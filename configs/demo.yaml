# The generic demo stack: a noisy sine, a low-pass filter and a sink. No AUV involved.
name: demo
seed: 7
clock: {mode: lockstep, duration: 20}
vehicle: {id: demo}
nodes:
  source: {type: "runtime.demo:Source", rate: 50, frequency: 0.5, noise: 0.1}
  filter: {type: "runtime.demo:Filter", rate: 50, tau: 0.2}
  sink: {type: "runtime.demo:Sink", rate: 10, stop_after: 10}
