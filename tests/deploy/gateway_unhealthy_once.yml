# The compose test's override (tests/deploy/compose.sh): a gateway that stays unhealthy in its
# container's first start, as one that never hears the loop (Fast DDS 2.9's secured pair that
# never starts talking, docs/security.md), and is healthy once started again — so that the test
# sees `mrac stack up` restart a service that runs unhealthy past half its timeout
# (docs/deploy.md). The mark of the first start lives on a volume of its own (/tmp is a tmpfs
# that each start of the container mounts anew); down --volumes removes it.
version: "2.4"
services:
  gateway:
    entrypoint: ["sh", "-c", "if [ -e /var/lib/nanomrac-once/started ]; then touch /var/lib/nanomrac-once/restarted; fi; touch /var/lib/nanomrac-once/started; exec \"$$@\"", "sh"]
    volumes:
      - "once:/var/lib/nanomrac-once"
    healthcheck:
      test: ["CMD-SHELL", "test -e /var/lib/nanomrac-once/restarted && mrac lab health --server localhost:50051 --ca /etc/nanomrac/pki/ca.pem --token-file /etc/nanomrac/tokens/viewer.token"]
volumes:
  once:
