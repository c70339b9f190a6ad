# The whole nanomrac stack on one Docker host: the digital twin (mrac-plant), the loop, the
# estimator, the recorder (recordings on a volume) and the gateway (TLS, tokens, published
# on 127.0.0.1 only), on one network with an explicit subnet, in a closed DDS domain.
# deploy/compose.sh up|demo|down drives it (image, certificates, tokens, DDS PKI, dockerd);
# to use docker-compose directly, set the variables below (defaults in brackets) — see
# docs/deploy.md.
#
#   NANOMRAC_IMAGE           the runtime image (deploy/docker/) [nanomrac/runtime:latest]
#   NANOMRAC_SECRETS         directory with pki/ (make_certs.sh), tokens/ (make_tokens.sh) and
#                            dds/<service>/ (make_dds_pki.sh: the public files, that service's
#                            identity and the discovery server's certificate) [../out/compose]
#   NANOMRAC_GATEWAY_PORT    the gateway's port on the host's 127.0.0.1 [50051]
#   NANOMRAC_SUBNET          the stack's network; docker's own pools are not used [198.19.200.0/24]
#   NANOMRAC_LOOP_CONFIG     the loop's configuration at start (in the image) [payload_step.yaml]
#   NANOMRAC_LOOP_RT_RUNTIME_US  SCHED_FIFO budget of the loop's cgroup, µs per second; needs a
#                            dockerd started with --cpu-rt-runtime (0: none, the loop runs
#                            without SCHED_FIFO and says so in its log) [0]
#
# DDS: UDPv4 only (deploy/dds/profiles.xml: no shared memory across containers). DDS
# Security is on (docs/security.md): each service authenticates with its own identity and
# may use only the topics its permissions grant; traffic is encrypted; a participant
# without the deployment's certificates sees nothing. Discovery is Fast DDS's simple
# discovery, by multicast on the stack's own bridge network. For discovery through a Fast
# DDS discovery server instead (networks that drop multicast), add
# docker-compose.discovery-server.yml — without DDS Security: Fast DDS 2.9 cannot
# authenticate through a discovery server (docs/security.md).
version: "2.4"

x-env: &env
  NANOMRAC_DOMAIN: "0"

x-service: &service
  image: ${NANOMRAC_IMAGE:-nanomrac/runtime:latest}
  init: true                      # PID 1 reaps and forwards SIGTERM; the services stop within 1 s
  restart: unless-stopped         # a crashed service comes back; the others carry on (docs/services.md)
  read_only: true                 # only the volumes and the tmpfs below are writable
  tmpfs: [/run/nanomrac, /tmp]    # /run/nanomrac/health: the lifecycle state, rewritten every second
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  stop_grace_period: 5s
  environment: *env
  healthcheck:                    # fresh (< 5 s) and not in fault: `mrac health`
    test: ["CMD", "mrac", "health", "/run/nanomrac/health"]
    interval: 2s
    timeout: 3s
    retries: 3
    start_period: 20s
  networks: [stack]

services:
  plant:
    <<: *service
    command: ["mrac-plant"]
    environment: {<<: *env, NANOMRAC_DDS_SECURITY: "/etc/nanomrac/dds-pki:plant"}
    volumes: ["${NANOMRAC_SECRETS:-../out/compose}/dds/plant:/etc/nanomrac/dds-pki:ro"]

  estimator:
    <<: *service
    command: ["mrac-estimator"]
    environment: {<<: *env, NANOMRAC_DDS_SECURITY: "/etc/nanomrac/dds-pki:estimator"}
    volumes: ["${NANOMRAC_SECRETS:-../out/compose}/dds/estimator:/etc/nanomrac/dds-pki:ro"]

  recorder:
    <<: *service
    command: ["mrac-recorder", "--dir", "/var/lib/nanomrac/recordings"]
    environment: {<<: *env, NANOMRAC_DDS_SECURITY: "/etc/nanomrac/dds-pki:recorder"}
    volumes: ["recordings:/var/lib/nanomrac/recordings", "${NANOMRAC_SECRETS:-../out/compose}/dds/recorder:/etc/nanomrac/dds-pki:ro"]

  loop:
    <<: *service
    command: ["mrac-loop", "--config", "/opt/nanomrac/configs/${NANOMRAC_LOOP_CONFIG:-payload_step.yaml}", "--configure"]
    environment: {<<: *env, NANOMRAC_DDS_SECURITY: "/etc/nanomrac/dds-pki:loop"}
    volumes: ["${NANOMRAC_SECRETS:-../out/compose}/dds/loop:/etc/nanomrac/dds-pki:ro"]
    # What a real-time service needs: SCHED_FIFO (SYS_NICE and, under RT group scheduling,
    # an RT budget for its cgroup) and locked memory (IPC_LOCK). With these capabilities
    # the rtprio and memlock limits do not apply (raising them in a container needs
    # SYS_RESOURCE, which this stack does not ask for). Refused, the loop runs on without
    # them and logs "real time not fully granted: ..." at the start of every realtime run;
    # lockstep runs do not need them.
    cap_add: [SYS_NICE, IPC_LOCK]
    cpu_rt_runtime: ${NANOMRAC_LOOP_RT_RUNTIME_US:-0}us
    depends_on:
      plant: {condition: service_healthy}

  gateway:
    <<: *service
    command: ["mrac-gateway", "--listen", "0.0.0.0:50051", "--tls-cert", "/etc/nanomrac/pki/server.pem",
              "--tls-key", "/etc/nanomrac/pki/server.key", "--tokens", "/etc/nanomrac/tokens/tokens",
              "--recordings", "/var/lib/nanomrac/recordings", "--state-dir", "/var/lib/nanomrac/gateway"]
    ports: ["127.0.0.1:${NANOMRAC_GATEWAY_PORT:-50051}:50051"]
    # Its DDS receive threads hand the live data to the clients' queues at SCHED_FIFO 10
    # (--listener-priority; under RT group scheduling nice -10 instead): SYS_NICE alone.
    cap_add: [SYS_NICE]
    environment: {<<: *env, NANOMRAC_DDS_SECURITY: "/etc/nanomrac/dds-pki:gateway"}
    volumes:
      - "recordings:/var/lib/nanomrac/recordings:ro"
      - "gateway-book:/var/lib/nanomrac/gateway"   # the run book: presets, run notes (docs/runs.md)
      - "${NANOMRAC_SECRETS:-../out/compose}/dds/gateway:/etc/nanomrac/dds-pki:ro"
      - "${NANOMRAC_SECRETS:-../out/compose}/pki:/etc/nanomrac/pki:ro"
      - "${NANOMRAC_SECRETS:-../out/compose}/tokens:/etc/nanomrac/tokens:ro"
    healthcheck:                  # grpc.health.v1 SERVING: the loop is reachable through DDS
      test: ["CMD", "mrac", "lab", "health", "--server", "localhost:50051", "--ca", "/etc/nanomrac/pki/ca.pem",
             "--token-file", "/etc/nanomrac/tokens/viewer.token"]
      interval: 2s
      timeout: 3s
      retries: 3
      start_period: 20s
    depends_on:
      loop: {condition: service_healthy}

networks:
  stack:
    ipam:
      config:
        - subnet: "${NANOMRAC_SUBNET:-198.19.200.0/24}"

volumes:
  recordings:
  gateway-book:
