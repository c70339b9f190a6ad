# Added to docker-compose.yml (deploy/compose.sh with NANOMRAC_COMPOSE_DISCOVERY=server, or
# `docker-compose -f docker-compose.yml -f docker-compose.discovery-server.yml`): discovery
# through a Fast DDS discovery server instead of multicast, for networks that drop multicast
# (a stack spread over hosts: docs/deploy.md). Every participant is a client of the server
# (unicast).
#
# WITHOUT DDS Security: Fast DDS 2.9 (Debian 12) cannot authenticate through a discovery
# server — the server never makes the secure discovery endpoints available, so secured
# clients find no one (secure discovery through a server came with Fast DDS 2.10); the
# services refuse the pair at start. This variant is an open DDS domain: docs/security.md.
#
#   NANOMRAC_DISCOVERY_IP    the discovery server's fixed address in NANOMRAC_SUBNET [198.19.200.10]
version: "2.4"

x-client: &client
  environment:
    NANOMRAC_DISCOVERY_SERVERS: "${NANOMRAC_DISCOVERY_IP:-198.19.200.10}:11811"
    NANOMRAC_DDS_SECURITY: ""     # off (above)
    NANOMRAC_DDS_OPEN: network    # an open domain is loopback-only unless asked: here, the stack's bridge
  depends_on:
    discovery: {condition: service_healthy}

services:
  discovery:
    image: ${NANOMRAC_IMAGE:-nanomrac/runtime:latest}
    init: true
    restart: unless-stopped
    read_only: true
    tmpfs: [/tmp]
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    stop_grace_period: 5s
    # Fast DDS's discovery server (fastdds-tools); -b keeps its state on the volume, so a
    # restarted server knows the participants that were already there; UDP only, the
    # services' lease (profiles.xml, nanomrac_discovery_server).
    command: ["fast-discovery-server", "-i", "0", "-l", "${NANOMRAC_DISCOVERY_IP:-198.19.200.10}", "-p", "11811", "-b",
              "-x", "nanomrac_discovery_server@/opt/nanomrac/dds/profiles.xml"]
    working_dir: /var/lib/nanomrac/discovery
    volumes: ["discovery:/var/lib/nanomrac/discovery"]
    networks:
      stack: {ipv4_address: "${NANOMRAC_DISCOVERY_IP:-198.19.200.10}"}
    healthcheck:                  # listening on UDP 11811 (0x2E23)
      test: ["CMD-SHELL", "grep -q ':2E23 ' /proc/net/udp"]
      interval: 2s
      timeout: 3s
      retries: 3

  plant: *client
  estimator: *client
  recorder: *client
  loop: *client
  gateway: *client

volumes:
  discovery:
