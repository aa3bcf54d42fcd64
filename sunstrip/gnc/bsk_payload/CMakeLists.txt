# The FineSunSensorMsg Basilisk extension message (bsk-sdk). Run by build.py:
#   cmake -S sunstrip/gnc/bsk_payload -B BUILD -DPython3_EXECUTABLE=... -Dbsk-sdk_DIR=...
#         -DSUNSTRIP_FSS_PACKAGE_DIR=OUT/sunstrip_fss_messaging
cmake_minimum_required(VERSION 3.18)
project(sunstrip_fss_messaging LANGUAGES C CXX)

find_package(bsk-sdk CONFIG REQUIRED)

if(NOT SUNSTRIP_FSS_PACKAGE_DIR)
  set(SUNSTRIP_FSS_PACKAGE_DIR "${CMAKE_CURRENT_BINARY_DIR}/sunstrip_fss_messaging")
endif()

bsk_generate_messages(
  OUTPUT_DIR "${SUNSTRIP_FSS_PACKAGE_DIR}"
  MSG_HEADERS "${CMAKE_CURRENT_SOURCE_DIR}/FineSunSensorMsgPayload.h"
)
