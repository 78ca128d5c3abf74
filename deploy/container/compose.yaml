# altraj with compose (podman compose / docker compose), from the repository root:
#
#   podman compose -f deploy/container/compose.yaml up --scale worker=4
#   podman compose -f deploy/container/compose.yaml --profile router up   # via zenohd
#
# The orchestrator serves study $ALTRAJ_STUDY (default "ascent"); its store is
# in the volume "altraj-data" (/data/ascent.h5 + journal). Restarting the
# service resumes the study (altraj-serve adds --resume when the store exists).
# Workers scale with --scale worker=N: one per CFD job slot of the host.
#
# Secure by default (docs/security.md): TLS, user/password and the ACL roles.
# Before the first start, from the repository root:
#   deploy/tls/make-certs.sh deploy/container/tls --dns orchestrator --client worker
#   printf 'worker:%s\n' "$ALTRAJ_ZENOH_PASSWORD" > deploy/container/users.txt
#   chmod 600 deploy/container/users.txt
# and export ALTRAJ_ZENOH_PASSWORD for the workers (compose passes it on).
name: altraj

services:
  orchestrator:
    build:
      context: ../..
      dockerfile: deploy/container/Containerfile
    image: altraj:latest
    # altraj-serve = altraj orchestrator, with --resume when the store exists
    entrypoint: ["altraj-serve"]
    command:
      - --study
      - ${ALTRAJ_STUDY:-ascent}
      - --out
      - /data/${ALTRAJ_STUDY:-ascent}.h5
      - --listen
      - tls/0.0.0.0:7447
      - --tls-ca
      - /etc/altraj/tls/ca.pem
      - --tls-cert
      - /etc/altraj/tls/router.pem
      - --tls-key
      - /etc/altraj/tls/router.key
      - --auth-dictionary
      - /etc/altraj/users.txt
      - --acl
      - /etc/altraj/acl.toml
    volumes:
      - altraj-data:/data
      - ./tls:/etc/altraj/tls:ro
      - ./users.txt:/etc/altraj/users.txt:ro
      - ../systemd/acl.toml:/etc/altraj/acl.toml:ro
    ports:
      - "7447:7447"  # for workers and monitors outside this compose project
    stop_signal: SIGTERM
    stop_grace_period: 10m  # collects the jobs in flight before it exits
    restart: on-failure

  worker:
    image: altraj:latest
    depends_on: [orchestrator]
    command:
      - worker
      - --connect
      - tls/orchestrator:7447
      - --tls-ca
      - /etc/altraj/tls/ca.pem
      - --user
      - worker
      - --study
      - ${ALTRAJ_STUDY:-ascent}
      - --adapter
      - ${ALTRAJ_ADAPTER:-representative}
    environment:
      - ALTRAJ_ZENOH_PASSWORD
    volumes:
      - ./tls/ca.pem:/etc/altraj/tls/ca.pem:ro
    stop_signal: SIGTERM
    stop_grace_period: 10m  # the current job finishes first
    restart: on-failure

  # Optional standalone router (profile "router"): run it, then point the
  # orchestrator (add: --connect tls/zenohd:7447) and workers (--connect
  # tls/zenohd:7447) at it. TLS: mount certificates and use
  # deploy/zenohd/router.json5 as its config.
  zenohd:
    profiles: [router]
    image: eclipse/zenoh:1.10.2  # same Zenoh version as the eclipse-zenoh wheel
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ../zenohd/router.json5:/etc/zenoh/router.json5:ro
      - ./tls:/etc/zenoh/tls:ro
    ports:
      - "7448:7447"

volumes:
  altraj-data:
