# CTest registration of the sphere-triax test suite and demos.
#
#   cmake -S . -B build -DPython3_EXECUTABLE=$PWD/.venv/bin/python
#   ctest --test-dir build -j2 --output-on-failure
#
# (`make ctest` does both.) The pytest suite is registered at 1 and 2 MPI processes with
# the PROCESSORS property, so `ctest -j` does not oversubscribe the machine; every demo is a
# test of its own. MPI comes from CMake's FindMPI, or else from the mpiexec beside the
# Python interpreter (the venv's mpich from the dolfinx-solver-real wheel).
cmake_minimum_required(VERSION 3.20)
project(sphere_triax NONE)
enable_testing()

find_package(Python3 REQUIRED COMPONENTS Interpreter)
get_filename_component(_py_bin "${Python3_EXECUTABLE}" DIRECTORY)
find_program(MPIEXEC_EXECUTABLE NAMES mpiexec mpirun HINTS "${_py_bin}" NO_DEFAULT_PATH)
if(NOT MPIEXEC_EXECUTABLE)
  find_package(MPI COMPONENTS C)
endif()
if(NOT MPIEXEC_EXECUTABLE)
  message(FATAL_ERROR "no mpiexec found: set MPIEXEC_EXECUTABLE")
endif()
if(NOT MPIEXEC_NUMPROC_FLAG)
  set(MPIEXEC_NUMPROC_FLAG "-n")
endif()

foreach(N 1 2)
  # -p no:cacheprovider: the ranks must not race on .pytest_cache
  add_test(NAME pytest_np${N}
    COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} ${N}
            ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider -m "not mpi and not slow"
            ${CMAKE_SOURCE_DIR}/tests
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(pytest_np${N} PROPERTIES PROCESSORS ${N} TIMEOUT 3600
                       ENVIRONMENT "MPLBACKEND=Agg")
endforeach()

file(GLOB _demos ${CMAKE_SOURCE_DIR}/demos/demo_*.py)
foreach(demo ${_demos})
  get_filename_component(_name ${demo} NAME_WE)
  add_test(NAME ${_name}
    COMMAND ${Python3_EXECUTABLE} ${demo} --out ${CMAKE_BINARY_DIR}/demo-results/${_name} --coarse
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(${_name} PROPERTIES PROCESSORS 1 TIMEOUT 3600 ENVIRONMENT "MPLBACKEND=Agg")
endforeach()
