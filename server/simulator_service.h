// The Simulator gRPC service: authenticate, convert proto <-> domain, one call into SimulatorCore.
#ifndef NAVCHAT_SERVER_SIMULATOR_SERVICE_H_
#define NAVCHAT_SERVER_SIMULATOR_SERVICE_H_

#include <memory>
#include <string>

#include "grpcpp/grpcpp.h"
#include "navchat/v1/simulator.grpc.pb.h"
#include "server/auth.h"
#include "server/simulator_core.h"

namespace navchat::server {

class SimulatorService final : public navchat::v1::Simulator::Service {
 public:
  SimulatorService(SimulatorCore* core, const Authenticator* auth) : core_(core), auth_(auth) {}

  grpc::Status ListScenes(grpc::ServerContext*, const v1::ListScenesRequest*, v1::ListScenesResponse*) override;
  grpc::Status ListEpisodes(grpc::ServerContext*, const v1::ListEpisodesRequest*, v1::ListEpisodesResponse*) override;
  grpc::Status StartSession(grpc::ServerContext*, const v1::StartSessionRequest*, v1::StartSessionResponse*) override;
  grpc::Status Observe(grpc::ServerContext*, const v1::ObserveRequest*, v1::ObserveResponse*) override;
  grpc::Status Act(grpc::ServerContext*, const v1::ActRequest*, v1::ActResponse*) override;
  grpc::Status ActBatch(grpc::ServerContext*, const v1::ActBatchRequest*, v1::ActBatchResponse*) override;
  grpc::Status Fork(grpc::ServerContext*, const v1::ForkRequest*, v1::ForkResponse*) override;
  grpc::Status Close(grpc::ServerContext*, const v1::CloseRequest*, v1::CloseResponse*) override;
  grpc::Status PlannerView(grpc::ServerContext*, const v1::PlannerViewRequest*, v1::PlannerViewResponse*) override;
  grpc::Status Score(grpc::ServerContext*, const v1::ScoreRequest*, v1::ScoreResponse*) override;

 private:
  absl::StatusOr<Principal> Caller(const grpc::ServerContext* context) const;
  SimulatorCore* core_;
  const Authenticator* auth_;
};

// Owns the core, the service and the grpc::Server.
class Server {
 public:
  struct Options {
    std::string address = "127.0.0.1:0";
    int max_message_bytes = 4 << 20;
  };
  // The core and authenticator are moved in; `bound_port` is set once started.
  static absl::StatusOr<std::unique_ptr<Server>> BuildAndStart(const Options& options,
                                                               std::unique_ptr<SimulatorCore> core,
                                                               Authenticator auth);
  int port() const { return port_; }
  SimulatorCore& core() { return *core_; }
  // Stops accepting calls; in-flight calls finish within `deadline`.
  void Shutdown(absl::Duration deadline = absl::Seconds(5));
  void Wait() { server_->Wait(); }

 private:
  std::unique_ptr<SimulatorCore> core_;
  std::unique_ptr<Authenticator> auth_;
  std::unique_ptr<SimulatorService> service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
};

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_SIMULATOR_SERVICE_H_
