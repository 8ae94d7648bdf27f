# Prometheus for deploy/compose.yaml: every navchat server's /metrics (--metrics-address 0.0.0.0:9464),
# by compose service name. The metrics: docs/protocol.md#logs-and-metrics.
global:
  scrape_interval: 15s
  evaluation_interval: 15s
scrape_configs:
- job_name: navchat-sim
  static_configs:
  - targets: [sim-1:9464, sim-2:9464, sim-3:9464]
- job_name: navchat-navigator
  static_configs:
  - targets: [navigator-1:9464, navigator-2:9464]
- job_name: navchat-guide
  static_configs:
  - targets: [guide:9464]
- job_name: navchat-coordinator
  static_configs:
  - targets: [coordinator:9464]
