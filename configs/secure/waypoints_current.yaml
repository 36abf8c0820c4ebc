# The way-point scenario with current (Fig. 9-14), locked down: TLS on the router endpoint,
# user/password authentication for every session, and an access-control policy under which only
# the controller may put thruster commands and only the supervisor may put mission targets.
#
# No key or password is in this file. The files below are read from ./secrets/ of the folder
# that `hil up` runs in (see README.md beside this file), or from elsewhere with --set, e.g.
#   --set zenoh.credentials=/etc/hil/credentials
#   --set zenoh.config.transport.link.tls.root_ca_certificate=/etc/hil/ca.pem
# Each process logs in as the user named after it (its process name, e.g. `plant` or
# `controller`, see `processes:`; `recorder` for the recorder;
# a tool as --set zenoh.identity=NAME) with that user's password from zenoh.credentials (lines
# `user:password`). Topics not listed below are dropped at the router: add new ones here.
extends: ../waypoints_current.yaml
name: waypoints_current_secure
description: "Way-points with current, behind TLS, user/password and access control"
zenoh:
  listen: ["tls/127.0.0.1:7447"]
  credentials: secrets/credentials
  config:                        # every session: trust the stack's CA
    transport:
      link:
        tls: {root_ca_certificate: secrets/ca.pem}
  router:                        # the orchestrator's router session only
    transport:
      link:
        tls: {listen_certificate: secrets/router.pem, listen_private_key: secrets/router.key}
      auth:
        usrpwd: {dictionary_file: secrets/credentials}
    access_control:
      enabled: true
      default_permission: deny   # whatever no rule allows is dropped at the router
      rules:
        - id: plumbing           # clock, acknowledgements, liveliness of the runtime
          permission: allow
          messages: [put, delete, declare_subscriber, query, reply, declare_queryable,
                     liveliness_token, liveliness_query, declare_liveliness_subscriber]
          key_exprs: ["hil/*/@clock/**", "hil/*/@node/**"]
        - id: subscribe          # anyone logged in may listen to any topic...
          permission: allow
          messages: [declare_subscriber]
          key_exprs: ["hil/**"]
        - id: deliver            # ...and receives what was let in
          permission: allow
          flows: [egress]
          messages: [put]
          key_exprs: ["hil/**"]
        - id: telemetry          # topics that steer nothing
          permission: allow
          flows: [ingress]
          messages: [put]
          key_exprs: ["hil/*/truth/**", "hil/*/thrusters/state", "hil/*/bridge/**",
                      "hil/*/sensors/**", "hil/*/nav/**", "hil/*/mission/status",
                      "hil/*/control/**", "hil/*/viz/**", "hil/*/stats/**",
                      "hil/*/faults/events/**"]
        - id: command
          permission: allow
          flows: [ingress]
          messages: [put]
          key_exprs: ["hil/*/thrusters/cmd"]
        - id: target
          permission: allow
          flows: [ingress]
          messages: [put]
          key_exprs: ["hil/*/mission/target"]
        - id: safety             # arm and e-stop: the operator's console
          permission: allow
          flows: [ingress]
          messages: [put]
          key_exprs: ["hil/*/safety/**"]
        - id: faults             # run-time fault requests (`hil fault`) to the orchestrator
          permission: allow
          messages: [query, reply]
          key_exprs: ["hil/*/@fault"]
      subjects:
        - {id: anyone}           # every session that passed user/password
        - {id: controller, usernames: [controller]}
        - {id: supervisor, usernames: [supervisor]}
        - {id: operator, usernames: [operator]}
      policies:
        - {id: everyone, rules: [plumbing, subscribe, deliver, telemetry], subjects: [anyone]}
        - {id: thrust, rules: [command], subjects: [controller]}
        - {id: mission, rules: [target], subjects: [supervisor]}
        - {id: console, rules: [safety, faults], subjects: [operator]}
