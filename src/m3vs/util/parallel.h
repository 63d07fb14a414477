// The one dynamic-scheduling parallel loop of the library (fusion, evaluation, the renderer):
// items of very different cost (image rows with and without objects, k-d tree blocks) are
// handed out one at a time, so no thread idles while another holds a long static chunk.
#pragma once

#include <cstdint>
#include <functional>

namespace m3vs {

// Runs body(i) once for every i in [0, n) on up to `threads` threads (<= 0: every core; never
// more than n), each taking the next unstarted index from a shared atomic counter. The calling
// thread is one of the workers; threads = 1 (or n = 1) runs the loop inline, in order.
// The first exception thrown by body is rethrown on the caller after every worker has stopped;
// once one is thrown no further index is started. body must be safe to call concurrently.
void ParallelForDynamic(int64_t n, int threads, const std::function<void(int64_t)>& body);

}  // namespace m3vs
