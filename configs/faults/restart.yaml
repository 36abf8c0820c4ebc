# Health policies: navigation and controller are restarted (up to 3 times, back-off 0.5 s,
# doubling); any other death ends the run. Real time only: lockstep cannot restart a node.
extends: ../waypoints_current.yaml
name: faults_restart
clock: {mode: realtime, duration: 60}
nodes:
  navigation: {on_failure: {restart: 3, backoff: 0.5}}
  controller: {on_failure: {restart: 3, backoff: 0.5}}
  supervisor: {on_failure: abort}
