# The `m3vs` executable: main.cc (the command table) plus one <name>_command.cc per command.
add_executable(m3vs_cli
  main.cc
  flags.cc
  eval_cloud_command.cc
  eval_depth_command.cc
  eval_sparse_command.cc
  adapt_command.cc
  eval_dtu_command.cc
  eval_tnt_command.cc
  fuse_command.cc
  import_colmap_command.cc
  infer_command.cc
  inspect_command.cc
  synth_command.cc
  train_command.cc
  reconstruct_command.cc
  demo_command.cc
  bench_command.cc
)
set_target_properties(m3vs_cli PROPERTIES OUTPUT_NAME m3vs RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
target_compile_definitions(m3vs_cli PRIVATE M3VS_VERSION="${PROJECT_VERSION}")
target_link_libraries(m3vs_cli PRIVATE m3vs CLI11::CLI11)
m3vs_set_warnings(m3vs_cli)
m3vs_use_pch(m3vs_cli)

# CLI smoke tests: `m3vs bench` at a tiny size writes its JSON, in fp32 and in bf16 training.
add_test(NAME cli_bench_smoke
    COMMAND m3vs_cli bench --mode train --width 64 --height 64 --num-depth 8 --warmup 0 --iters 1
            --json ${PROJECT_BINARY_DIR}/cli_bench_smoke.json)
add_test(NAME cli_bench_bf16_training
    COMMAND m3vs_cli bench --mode train --precision bf16 --width 64 --height 64 --num-depth 8
            --warmup 0 --iters 1 --json ${PROJECT_BINARY_DIR}/cli_bench_bf16.json)
# An unwritable allocation trace is a clear error naming the path, exit 1 (not an abort).
add_test(NAME cli_unwritable_alloc_trace
    COMMAND ${CMAKE_COMMAND} -E env M3VS_ALLOC_TRACE=${PROJECT_BINARY_DIR}/no-such-dir/trace.txt
            $<TARGET_FILE:m3vs_cli> bench --width 64 --height 64 --num-depth 8 --warmup 0 --iters 1)
set_tests_properties(cli_unwritable_alloc_trace PROPERTIES WILL_FAIL TRUE)
add_test(NAME cli_unwritable_alloc_trace_message
    COMMAND ${CMAKE_COMMAND} -E env M3VS_ALLOC_TRACE=${PROJECT_BINARY_DIR}/no-such-dir/trace.txt
            $<TARGET_FILE:m3vs_cli> bench --width 64 --height 64 --num-depth 8 --warmup 0 --iters 1)
set_tests_properties(cli_unwritable_alloc_trace_message PROPERTIES
    PASS_REGULAR_EXPRESSION "ERROR\\] [^\n]*no-such-dir/trace.txt: cannot write the allocation trace"
    FAIL_REGULAR_EXPRESSION "terminate called")
# eval-sparse reads the shipped real scan's sparse points (no depth maps: '-') and reports them.
add_test(NAME cli_eval_sparse_points
    COMMAND m3vs_cli eval-sparse - ${PROJECT_SOURCE_DIR}/data/real/herz-jesus-p8
            --json ${PROJECT_BINARY_DIR}/cli_eval_sparse.json)
set_tests_properties(cli_eval_sparse_points PROPERTIES
    PASS_REGULAR_EXPRESSION "sparse points: 5303 observations")
# adapt on a folder that is no scan: a clear error and exit 1, no model written.
add_test(NAME cli_adapt_not_a_scan
    COMMAND m3vs_cli adapt ${PROJECT_SOURCE_DIR}/docs --out ${PROJECT_BINARY_DIR}/cli_adapt.ckpt
            --steps 1)
set_tests_properties(cli_adapt_not_a_scan PROPERTIES
    PASS_REGULAR_EXPRESSION "ERROR\\] [^\n]*docs[^\n]*not a scan folder")
# The one-command ablation suite, end to end at a tiny budget (3 steps, one seed, one study, no
# real scans): its table has measured numbers beside the paper's.
add_test(NAME cli_ablations_smoke
    COMMAND ${PROJECT_SOURCE_DIR}/scripts/ablations.sh --budget 0.01 --seeds 1 --studies normal
            --no-real --threads 1 --m3vs $<TARGET_FILE:m3vs_cli>
            --out ${PROJECT_BINARY_DIR}/cli_ablations_smoke)
set_tests_properties(cli_ablations_smoke PROPERTIES TIMEOUT 900
    PASS_REGULAR_EXPRESSION "\\| without normal-depth consistency \\| 58.8 / 74.8 / 83.8 \\| [0-9]")
# reconstruct end to end on a small synthetic scan with the shipped model: inference, fusion and
# the DTU and depth scores against the scan's ground truth, all written.
add_test(NAME cli_synth_small_scan
    COMMAND m3vs_cli synth --out ${PROJECT_BINARY_DIR}/cli_small --layout scan --scans 1 --views 5
            --width 160 --height 128 --seed 3 --no-progress)
set_tests_properties(cli_synth_small_scan PROPERTIES FIXTURES_SETUP cli_small_scan)
add_test(NAME cli_reconstruct_small_scan
    COMMAND m3vs_cli reconstruct ${PROJECT_BINARY_DIR}/cli_small/scan1
            --checkpoint ${PROJECT_SOURCE_DIR}/models/m3vs-synthetic.ckpt
            --out ${PROJECT_BINARY_DIR}/cli_small_rec --num-depth 48 --interval-scale 4.24)
set_tests_properties(cli_reconstruct_small_scan PROPERTIES FIXTURES_REQUIRED cli_small_scan
    PASS_REGULAR_EXPRESSION "DTU overall +[0-9.]+ mm[^\n]*\n[^\n]*depth MAE")
# Every command as a user runs it (tests/cli_test.py): the happy path on the small synthetic scan,
# with its outputs' shapes and values checked, and a missing file, a bad flag value and a wrong
# layout, each of which must exit 1 with a cause naming the path or flag and leave no output.
foreach(command help empty synth import-colmap inspect train infer fuse eval-depth eval-sparse adapt
        eval-dtu eval-tnt reconstruct demo eval-cloud bench)
  add_test(NAME cli_${command}
      COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/cli_test.py
              --m3vs $<TARGET_FILE:m3vs_cli> --scan ${PROJECT_BINARY_DIR}/cli_small/scan1
              --work ${PROJECT_BINARY_DIR}/cli_test/${command} ${command})
  set_tests_properties(cli_${command} PROPERTIES FIXTURES_REQUIRED cli_small_scan TIMEOUT 900
      PASS_REGULAR_EXPRESSION "cli_test ${command}: OK")
endforeach()
# The README's command block, run as written (scripts/readme-walkthrough.sh).
add_test(NAME readme_walkthrough
    COMMAND ${PROJECT_SOURCE_DIR}/scripts/readme-walkthrough.sh --m3vs $<TARGET_FILE:m3vs_cli>
            --work ${PROJECT_BINARY_DIR}/readme-walkthrough)
set_tests_properties(readme_walkthrough PROPERTIES TIMEOUT 1800
    PASS_REGULAR_EXPRESSION "README walkthrough: all [0-9]+ lines ran")
