# The way-point scenario with current (Fig. 9-14), locked down: TLS on the router endpoint,
# user/password authentication for every session, and the access-control policy generated from
# the node graph (runtime/acl.py, printed by `hil acl`): every topic has one owner, the node that
# publishes it, and only that node's identity may put it; the plumbing is owned the same way.
#
# No key or password is in this file. The files below are read from ./secrets/ of the folder
# that `hil up` runs in (see README.md beside this file), or from elsewhere with --set, e.g.
#   --set zenoh.credentials=/etc/hil/credentials
#   --set zenoh.config.transport.link.tls.root_ca_certificate=/etc/hil/ca.pem
# Each process logs in as the user named after it (its process name, e.g. `plant` or
# `controller`, see `processes:`; `recorder` for the recorder;
# a tool as --set zenoh.identity=NAME) with that user's password from zenoh.credentials (lines
# `user:password`). A hand-written zenoh.router.access_control would replace the generated policy
# (with a warning for each put it grants that the graph does not).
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
