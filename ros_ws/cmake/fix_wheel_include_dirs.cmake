# Given to CMake through CMAKE_PROJECT_INCLUDE by scripts/setup.sh when ROS 2 comes from PyPI wheels.
#
# The wheels' exported CMake targets carry the include folders of the Python they were built with
# (/opt/python/cp311-cp311/...), which do not exist on this machine, so CMake's generate step fails
# with "includes non-existent path". At the end of the top-level CMakeLists this rewrites those
# folders in every imported target to this interpreter's Python and NumPy include folders.
# On a real ROS 2 install no target carries such a folder and nothing changes.

find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)

function(bci_fix_wheel_include_dirs)
  get_directory_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_fixed "")
    set(_changed FALSE)
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^/opt/python/cp[0-9]+-cp[0-9]+/include/python")
        list(APPEND _fixed ${Python3_INCLUDE_DIRS})
        set(_changed TRUE)
      elseif(_dir MATCHES "^/opt/python/cp[0-9]+-cp[0-9]+/lib/python.*/numpy/")
        list(APPEND _fixed ${Python3_NumPy_INCLUDE_DIRS})
        set(_changed TRUE)
      else()
        list(APPEND _fixed "${_dir}")
      endif()
    endforeach()
    if(_changed)
      list(REMOVE_DUPLICATES _fixed)
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL bci_fix_wheel_include_dirs)
