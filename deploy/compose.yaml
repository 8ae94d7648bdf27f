# navchat on one Docker host: 3 simulator replicas, 2 navigators, a guide, the coordinator and Prometheus,
# mutual TLS on every hop. The replicas share one network alias, `sim` (the navigators' `navigator`), so
# dns:///sim:50051 resolves to all of them and gRPC balances round_robin. The world is the image's
# built-in one (/opt/navchat/world). docs/deploy.md has the whole recipe:
#   deploy/k8s/make-secrets.sh ~/navchat-secrets               # CA, certificates, token key, credentials
#   NAVCHAT_SECRETS=~/navchat-secrets docker-compose -f deploy/compose.yaml up -d --build
#   NAVCHAT_SECRETS=~/navchat-secrets docker-compose -f deploy/compose.yaml --profile eval up eval-merge
# Ports on the host (loopback only): coordinator 50054, Prometheus 9090.

x-navchat: &navchat
  image: ${NAVCHAT_IMAGE:-navchat:dev}
  build:
    context: ..
    dockerfile: deploy/container/Dockerfile
  restart: unless-stopped
  stop_grace_period: 40s  # > --drain-seconds + --shutdown-grace-seconds

x-sim: &sim
  <<: *navchat
  command:
  - navchat-sim
  - --address=0.0.0.0:50051
  - --health-address=0.0.0.0:8081
  - --metrics-address=0.0.0.0:9464
  - --data=/opt/navchat/world
  - --hidden-splits=val_unseen,test
  - --credentials=/run/secrets/credentials
  - --token-key-file=/run/secrets/token_key
  - --game-token-key-file=/run/secrets/game_token_key  # verifies the coordinator's per-game navigator tokens
  - --tls-cert=/run/secrets/sim_crt
  - --tls-key=/run/secrets/sim_key
  - --tls-client-ca=/run/secrets/ca_crt
  - --score-ledger=/var/lib/navchat/ledger  # shared: once-a-run scores and run limits hold across replicas
  - --max-connection-age-seconds=300
  - --drain-seconds=5
  - --shutdown-grace-seconds=20
  secrets: [credentials, token_key, game_token_key, sim_crt, sim_key, ca_crt]
  volumes: [ledger:/var/lib/navchat/ledger]
  networks:
    navchat:
      aliases: [sim]

x-navigator: &navigator
  <<: *navchat
  command:
  - navchat-navigator
  - --address=0.0.0.0:50052
  - --health-address=0.0.0.0:8081
  - --metrics-address=0.0.0.0:9464
  - --sim=dns:///sim:50051
  - --sim-tls-ca=/run/secrets/ca_crt
  - --sim-tls-client-cert=/run/secrets/navigator_crt
  - --sim-tls-client-key=/run/secrets/navigator_key
  - --data=/opt/navchat/world
  - --policy=teacher  # the oracle baseline, no checkpoint needed; learned:CKPT with a volume holding CKPT,
                      # and then neither --oracle-token-file nor the oracle_token secret (docs/security.md)
  - --questioner=scripted
  - --oracle-token-file=/run/secrets/oracle_token
  - --credentials=/run/secrets/callers
  - --tls-cert=/run/secrets/navigator_crt
  - --tls-key=/run/secrets/navigator_key
  - --tls-client-ca=/run/secrets/ca_crt
  - --max-connection-age-seconds=300
  - --drain-seconds=5
  - --shutdown-grace-seconds=20
  secrets: [callers, oracle_token, navigator_crt, navigator_key, ca_crt]
  networks:
    navchat:
      aliases: [navigator]
  depends_on: [sim-1, sim-2, sim-3]

# One shard of a sharded evaluation (profile `eval`): each writes /var/lib/navchat/results/shard-I.
x-eval: &eval
  <<: *navchat
  restart: "no"
  profiles: [eval]
  secrets: [evaluator_token, eval_crt, eval_key, ca_crt]
  volumes: [results:/var/lib/navchat/results]
  networks: [navchat]
  depends_on: [coordinator]

services:
  sim-1: *sim
  sim-2: *sim
  sim-3: *sim
  navigator-1: *navigator
  navigator-2: *navigator

  guide:
    <<: *navchat
    command:
    - navchat-guide
    - --address=0.0.0.0:50053
    - --health-address=0.0.0.0:8081
    - --metrics-address=0.0.0.0:9464
    - --sim=dns:///sim:50051
    - --sim-tls-ca=/run/secrets/ca_crt
    - --sim-tls-client-cert=/run/secrets/guide_crt
    - --sim-tls-client-key=/run/secrets/guide_key
    - --data=/opt/navchat/world
    - --policy=scripted
    - --token-file=/run/secrets/guide_token
    - --credentials=/run/secrets/callers
    - --tls-cert=/run/secrets/guide_crt
    - --tls-key=/run/secrets/guide_key
    - --tls-client-ca=/run/secrets/ca_crt
    - --drain-seconds=5
    - --shutdown-grace-seconds=20
    secrets: [callers, guide_token, guide_crt, guide_key, ca_crt]
    networks: [navchat]
    depends_on: [sim-1, sim-2, sim-3]

  coordinator:
    <<: *navchat
    command:
    - navchat-coordinator
    - --address=0.0.0.0:50054
    - --health-address=0.0.0.0:8081
    - --metrics-address=0.0.0.0:9464
    - --sim=dns:///sim:50051
    - --navigator=dns:///navigator:50052
    - --guide=dns:///guide:50053
    - --tls-ca=/run/secrets/ca_crt
    - --tls-client-cert=/run/secrets/coordinator_crt
    - --tls-client-key=/run/secrets/coordinator_key
    - --navigator-token-file=/run/secrets/navigator_token
    - --guide-name=guide
    - --credentials=/run/secrets/callers
    - --game-token-key-file=/run/secrets/game_token_key  # the navigators get per-game tokens, not navigator_token
    - --tls-cert=/run/secrets/coordinator_crt
    - --tls-key=/run/secrets/coordinator_key
    - --tls-client-ca=/run/secrets/ca_crt
    - --drain-seconds=5
    - --shutdown-grace-seconds=20
    secrets: [callers, navigator_token, game_token_key, coordinator_crt, coordinator_key, ca_crt]
    networks: [navchat]
    ports: ["127.0.0.1:50054:50054"]  # its certificate names localhost: navchat eval --coordinator localhost:50054
    depends_on: [navigator-1, navigator-2, guide]

  prometheus:
    image: ${PROMETHEUS_IMAGE:-docker.io/prom/prometheus:v2.53.0}
    command: [--config.file=/etc/prometheus/prometheus.yml, --storage.tsdb.path=/prometheus]
    volumes: ["./prometheus.yml:/etc/prometheus/prometheus.yml:ro"]
    networks: [navchat]
    ports: ["127.0.0.1:9090:9090"]
    restart: unless-stopped

  # docker-compose --profile eval up eval-merge: both shards, then their merge into results/merged.
  eval-0:
    <<: *eval
    command:
    - navchat
    - eval
    - --coordinator=dns:///coordinator:50054
    - --tls-ca=/run/secrets/ca_crt
    - --tls-client-cert=/run/secrets/eval_crt
    - --tls-client-key=/run/secrets/eval_key
    - --token-file=/run/secrets/evaluator_token
    - --split=val_unseen
    - --history=target,last-qa,all
    - --parallel=4
    - --resume
    - --quiet
    - --shard=0/2
    - --out=/var/lib/navchat/results/shard-0
  eval-1:
    <<: *eval
    command:
    - navchat
    - eval
    - --coordinator=dns:///coordinator:50054
    - --tls-ca=/run/secrets/ca_crt
    - --tls-client-cert=/run/secrets/eval_crt
    - --tls-client-key=/run/secrets/eval_key
    - --token-file=/run/secrets/evaluator_token
    - --split=val_unseen
    - --history=target,last-qa,all
    - --parallel=4
    - --resume
    - --quiet
    - --shard=1/2
    - --out=/var/lib/navchat/results/shard-1
  eval-merge:
    <<: *navchat
    restart: "no"
    profiles: [eval]
    command:
    - navchat
    - eval
    - merge
    - --out=/var/lib/navchat/results/merged
    - /var/lib/navchat/results/shard-0
    - /var/lib/navchat/results/shard-1
    volumes: [results:/var/lib/navchat/results]
    networks: [navchat]
    depends_on:
      eval-0: {condition: service_completed_successfully}
      eval-1: {condition: service_completed_successfully}

networks:
  navchat: {}

volumes:
  results: {}  # the evaluation's shards and their merge (docker-compose cp eval-merge:... or a bind mount)
  ledger: {}   # the simulator replicas' shared score ledger

# make-secrets.sh's files, bind-mounted read-only at /run/secrets/NAME; each service lists only the ones it
# needs (credentials and callers hold token hashes, no token; DeployManifestsTest checks every mount).
secrets:
  credentials: {file: "${NAVCHAT_SECRETS:?NAVCHAT_SECRETS: the folder deploy/k8s/make-secrets.sh made}/credentials.json"}
  callers: {file: "${NAVCHAT_SECRETS:?}/callers.json"}
  token_key: {file: "${NAVCHAT_SECRETS:?}/token-key"}
  game_token_key: {file: "${NAVCHAT_SECRETS:?}/game-token-key"}
  navigator_token: {file: "${NAVCHAT_SECRETS:?}/navigator.token"}
  guide_token: {file: "${NAVCHAT_SECRETS:?}/guide.token"}
  oracle_token: {file: "${NAVCHAT_SECRETS:?}/oracle.token"}
  evaluator_token: {file: "${NAVCHAT_SECRETS:?}/evaluator.token"}
  ca_crt: {file: "${NAVCHAT_SECRETS:?}/ca.crt"}
  sim_crt: {file: "${NAVCHAT_SECRETS:?}/sim.crt"}
  sim_key: {file: "${NAVCHAT_SECRETS:?}/sim.key"}
  navigator_crt: {file: "${NAVCHAT_SECRETS:?}/navigator.crt"}
  navigator_key: {file: "${NAVCHAT_SECRETS:?}/navigator.key"}
  guide_crt: {file: "${NAVCHAT_SECRETS:?}/guide.crt"}
  guide_key: {file: "${NAVCHAT_SECRETS:?}/guide.key"}
  coordinator_crt: {file: "${NAVCHAT_SECRETS:?}/coordinator.crt"}
  coordinator_key: {file: "${NAVCHAT_SECRETS:?}/coordinator.key"}
  eval_crt: {file: "${NAVCHAT_SECRETS:?}/eval.crt"}
  eval_key: {file: "${NAVCHAT_SECRETS:?}/eval.key"}
