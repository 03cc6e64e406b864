# tf2_msgs's two messages, built with the rosidl generators PyPI has (package.xml says why).
# scripts/build_tf2_msgs.sh configures it with the virtual environment as the ament prefix:
#   AMENT_PREFIX_PATH=VENV cmake -DCMAKE_PREFIX_PATH=VENV -DCMAKE_INSTALL_PREFIX=VENV
#     -DPython3_EXECUTABLE=VENV/bin/python
# (without AMENT_PREFIX_PATH the generators find no 'rosidl_typesupport_c').
cmake_minimum_required(VERSION 3.21)  # the IMPORTED_TARGETS directory property
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

# The PyPI wheels export their *__rosidl_generator_py targets with the include folder of
# the machine that built the wheels (/opt/python/cp311-cp311/include/python3.11), which
# does not exist here, and CMake refuses a target that links one. Keep only the folders
# that exist; the generator finds this Python's own headers through Python3_EXECUTABLE.
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  if(_target MATCHES "__rosidl_generator_py$")
    get_target_property(_folders ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(_folders)
      set(_existing "")
      foreach(_folder IN LISTS _folders)
        if(EXISTS "${_folder}")
          list(APPEND _existing "${_folder}")
        endif()
      endforeach()
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_existing}")
    endif()
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
