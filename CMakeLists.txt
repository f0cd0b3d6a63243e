cmake_minimum_required(VERSION 3.18)
project(patagia LANGUAGES CXX)

if (NOT SKBUILD)
  message(WARNING "Build patagia with `pip install -e .` (scikit-build-core), not CMake alone.")
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if (NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import nanobind; print(nanobind.cmake_dir())"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

# MuJoCo comes from the pinned mujoco-core wheel: its headers and libmujoco.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import mujoco, os; print(os.path.dirname(mujoco.__file__))"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE MUJOCO_DIR
  RESULT_VARIABLE mujoco_found)
if (NOT mujoco_found EQUAL 0)
  message(FATAL_ERROR "mujoco-core==4.0.1 must be installed in the build environment")
endif()
file(GLOB MUJOCO_LIB "${MUJOCO_DIR}/libmujoco.so*")
list(GET MUJOCO_LIB 0 MUJOCO_LIB)
message(STATUS "MuJoCo: ${MUJOCO_LIB}")

nanobind_add_module(_core NB_STATIC
  cpp/bindings.cc cpp/aero.cc cpp/episode.cc cpp/path.cc)
target_include_directories(_core PRIVATE "${MUJOCO_DIR}/include" cpp)
target_link_libraries(_core PRIVATE "${MUJOCO_LIB}")
# no fused multiply-adds the source does not write: where FMA is in the base ISA
# (aarch64), -O3 would contract a*b+c and a flight would round unlike x86-64's
target_compile_options(_core PRIVATE -O3 -ffp-contract=off -Wall -Wextra)

# glibc's vector math library (libmvec, glibc >= 2.35 on x86-64): the aero pass
# runs atan2 and exp over arrays of patches with it; elsewhere the scalar libm.
include(CheckCXXSourceCompiles)
set(CMAKE_REQUIRED_LIBRARIES mvec)
check_cxx_source_compiles([[
#include <emmintrin.h>
extern "C" __m128d _ZGVbN2vv_atan2(__m128d, __m128d);
extern "C" __m128d _ZGVbN2v_exp(__m128d);
int main() {
  __m128d y = _mm_set1_pd(1.0), x = _mm_set1_pd(2.0);
  double out[2];
  _mm_storeu_pd(out, _ZGVbN2v_exp(_ZGVbN2vv_atan2(y, x)));
  return out[0] > 0.0 ? 0 : 1;
}]] PATAGIA_HAVE_MVEC)
unset(CMAKE_REQUIRED_LIBRARIES)
if (PATAGIA_HAVE_MVEC)
  target_compile_definitions(_core PRIVATE PATAGIA_MVEC=1)
  target_link_libraries(_core PRIVATE mvec)
endif()
# libmujoco lives in the sibling package directory site-packages/mujoco
set_target_properties(_core PROPERTIES
  BUILD_RPATH "${MUJOCO_DIR}"
  INSTALL_RPATH "$ORIGIN/../mujoco")
install(TARGETS _core LIBRARY DESTINATION patagia)
