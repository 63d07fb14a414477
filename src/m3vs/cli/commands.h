// The CLI's commands. Each is `int RunXCommand(int argc, char** argv)` (argv[0] is the command
// name) defined in its own <name>_command.cc, and listed once in the table in main.cc.
#pragma once

namespace m3vs::cli {

int RunImportColmapCommand(int argc, char** argv);
int RunInferCommand(int argc, char** argv);
int RunEvalCloudCommand(int argc, char** argv);
int RunEvalDepthCommand(int argc, char** argv);
int RunEvalSparseCommand(int argc, char** argv);
int RunAdaptCommand(int argc, char** argv);
int RunEvalDtuCommand(int argc, char** argv);
int RunEvalTntCommand(int argc, char** argv);
int RunFuseCommand(int argc, char** argv);
int RunInspectCommand(int argc, char** argv);
int RunSynthCommand(int argc, char** argv);
int RunTrainCommand(int argc, char** argv);
int RunReconstructCommand(int argc, char** argv);
int RunDemoCommand(int argc, char** argv);
int RunBenchCommand(int argc, char** argv);

}  // namespace m3vs::cli
