// StartJobPool in a build without MPI (SILOTWIN_MPI=OFF): always the local pool, and a refusal
// under an MPI launcher, where every rank would otherwise run the whole command.
#include "silotwin/core/error.hpp"
#include "silotwin/parallel/job_pool.hpp"

namespace silotwin::parallel {

std::unique_ptr<JobPool> StartJobPool(JobHandler handler, unsigned local_workers) {
  if (LaunchedByMpiLauncher())
    throw InputError(
        "this silotwin was built without MPI (SILOTWIN_MPI=OFF): run it without mpirun or srun, "
        "or rebuild with MPI");
  return MakeLocalJobPool(std::move(handler), local_workers);
}

}  // namespace silotwin::parallel
