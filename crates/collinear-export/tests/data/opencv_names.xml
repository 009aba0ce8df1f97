<?xml version="1.0"?>
<opencv_storage>
<image_names>
  "" plain "a&#x0a;b" "a&#x0d;&#x0a;b" "tab&#x09;here" "q&quot;uote"
  "s&apos;ingle" back\slash "col: on" "# hash" "a # b" " lead" "trail "
  "&lt;lt&gt;&amp;amp;]]&gt;" del "ctl&#x01;&#x1f;"
  "ünï©ødé ✓ 𝄞" " lsnel" "- item" "[a, b]" "quoted"
  "&lt;![CDATA[x]]&gt;" "&amp;#x0a;" \x41\n "% %YAML" "---"
  "key: value # c"</image_names>
</opencv_storage>
