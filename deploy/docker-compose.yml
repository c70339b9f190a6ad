# The whole nanomrac stack on one Docker host: the digital twin (mrac-plant), the loop, the
# estimator, the recorder (recordings on a volume), the gateway (TLS, tokens, published on
# 127.0.0.1 only) and a Fast DDS discovery server, on one network with an explicit subnet.
# deploy/compose.sh up|demo|down drives it (image, certificates, tokens, dockerd); to use
# docker-compose directly, set the variables below (defaults in brackets) — see docs/deploy.md.
#
#   NANOMRAC_IMAGE           the runtime image (deploy/docker/) [nanomrac/runtime:latest]
#   NANOMRAC_SECRETS         directory with pki/ (make_certs.sh) and tokens/ (make_tokens.sh) [../out/compose]
#   NANOMRAC_GATEWAY_PORT    the gateway's port on the host's 127.0.0.1 [50051]
#   NANOMRAC_SUBNET          the stack's network; docker's own pools are not used [198.19.200.0/24]
#   NANOMRAC_DISCOVERY_IP    the discovery server's fixed address, in that subnet [198.19.200.10]
#   NANOMRAC_LOOP_CONFIG     the loop's configuration at start (in the image) [payload_step.yaml]
#   NANOMRAC_LOOP_RT_RUNTIME_US  SCHED_FIFO budget of the loop's cgroup, µs per second; needs a
#                            dockerd started with --cpu-rt-runtime (0: none, the loop runs
#                            without SCHED_FIFO and says so in its log) [0]
#
# DDS: every participant is a client of the discovery server (unicast, no multicast
# needed), on UDPv4 only (deploy/dds/profiles.xml: no shared memory across containers).
version: "2.4"

x-service: &service
  image: ${NANOMRAC_IMAGE:-nanomrac/runtime:latest}
  init: true                      # PID 1 reaps and forwards SIGTERM; the services stop within 1 s
  restart: unless-stopped         # a crashed service comes back; the others carry on (docs/services.md)
  read_only: true                 # only the volumes and the tmpfs below are writable
  tmpfs: [/run/nanomrac, /tmp]    # /run/nanomrac/health: the lifecycle state, rewritten every second
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  stop_grace_period: 5s
  environment:
    NANOMRAC_DOMAIN: "0"
    NANOMRAC_DISCOVERY_SERVERS: "${NANOMRAC_DISCOVERY_IP:-198.19.200.10}:11811"
  healthcheck:                    # fresh (< 5 s) and not in fault: `mrac health`
    test: ["CMD", "mrac", "health", "/run/nanomrac/health"]
    interval: 2s
    timeout: 3s
    retries: 3
    start_period: 20s
  networks: [stack]
  depends_on:
    discovery: {condition: service_healthy}

services:
  discovery:
    <<: *service
    # Fast DDS's discovery server (fastdds-tools); -b keeps its state on the volume, so a
    # restarted server knows the participants that were already there.
    command: ["fast-discovery-server", "-i", "0", "-l", "${NANOMRAC_DISCOVERY_IP:-198.19.200.10}", "-p", "11811", "-b"]
    working_dir: /var/lib/nanomrac/discovery
    volumes: ["discovery:/var/lib/nanomrac/discovery"]
    networks:
      stack: {ipv4_address: "${NANOMRAC_DISCOVERY_IP:-198.19.200.10}"}
    healthcheck:                  # listening on UDP 11811 (0x2E23)
      test: ["CMD-SHELL", "grep -q ':2E23 ' /proc/net/udp"]
      interval: 2s
      timeout: 3s
      retries: 3
    depends_on: []

  plant:
    <<: *service
    command: ["mrac-plant"]

  estimator:
    <<: *service
    command: ["mrac-estimator"]

  recorder:
    <<: *service
    command: ["mrac-recorder", "--dir", "/var/lib/nanomrac/recordings"]
    volumes: ["recordings:/var/lib/nanomrac/recordings"]

  loop:
    <<: *service
    command: ["mrac-loop", "--config", "/opt/nanomrac/configs/${NANOMRAC_LOOP_CONFIG:-payload_step.yaml}", "--configure"]
    # What a real-time service needs: SCHED_FIFO (SYS_NICE and, under RT group scheduling,
    # an RT budget for its cgroup) and locked memory (IPC_LOCK). With these capabilities
    # the rtprio and memlock limits do not apply (raising them in a container needs
    # SYS_RESOURCE, which this stack does not ask for). Refused, the loop runs on without
    # them and logs "real time not fully granted: ..." at the start of every realtime run;
    # lockstep runs do not need them.
    cap_add: [SYS_NICE, IPC_LOCK]
    cpu_rt_runtime: ${NANOMRAC_LOOP_RT_RUNTIME_US:-0}us
    depends_on:
      discovery: {condition: service_healthy}
      plant: {condition: service_healthy}

  gateway:
    <<: *service
    command: ["mrac-gateway", "--listen", "0.0.0.0:50051", "--tls-cert", "/etc/nanomrac/pki/server.pem",
              "--tls-key", "/etc/nanomrac/pki/server.key", "--tokens", "/etc/nanomrac/tokens/tokens",
              "--recordings", "/var/lib/nanomrac/recordings"]
    ports: ["127.0.0.1:${NANOMRAC_GATEWAY_PORT:-50051}:50051"]
    volumes:
      - "recordings:/var/lib/nanomrac/recordings:ro"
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
      discovery: {condition: service_healthy}
      loop: {condition: service_healthy}

networks:
  stack:
    ipam:
      config:
        - subnet: "${NANOMRAC_SUBNET:-198.19.200.0/24}"

volumes:
  recordings:
  discovery:
